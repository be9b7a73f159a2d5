"""``rig wand ...``: frame pairs of a waved wand, and the pair's calibration from them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from calib import WandMethod
from calib.progress import ProgressCallback
from rig.app.errors import Failure
from rig.config import RigConfig
from rig.records import SessionDirectory, WandResult


def acquire(
    out: Path, config: RigConfig, frames: int, dry_run: bool, seed: int, resume: bool, progress: Callable[[int, int], None]
) -> tuple[str, str | None]:
    """Record the pairs; the line saying so and the pair-skew summary, or Failure for a
    session that was interrupted (exit 130) or failed."""
    from rig.acquisition.wand import acquire_wand
    from rig.session import resume_command
    from rig.wand import pair_skew_summary

    if not dry_run and not resume and config.wand is None:
        raise Failure("no wand cameras configured: add a [wand] section with its [[wand.cameras]] (docs/config.md), or use --dry-run")
    session, status = acquire_wand(out, config, frames, dry_run=dry_run, seed=seed, on_frame=progress, resume=resume)
    kept = session.frame_count()
    if status == "interrupted":
        raise Failure(
            f"interrupted; {kept} frame pairs kept in {out}; continue with {resume_command('rig wand acquire', out, config)}", exit_code=130
        )
    if status == "failed":
        raise Failure(f"wand acquisition failed: {session.read().reason}; {kept} frame pairs are kept in {out}")
    return f"wand session complete: {kept} frame pairs in {out}", pair_skew_summary(session.wand_frames())


def calibrate(
    session: Path, method: WandMethod, out: Path | None, export_format: str, progress: ProgressCallback
) -> tuple[WandResult, WandResult | None, list[Path], str | None]:
    """Calibrate the pair (wand_calibration.json and the report); for --method es the bundle
    adjustment of the same frames beside it (not saved); the files ``--out`` wrote and the
    pair-skew summary."""
    from rig.export import check_pair_format, export_pair
    from rig.wand import pair_skew_summary, wand_session_calibrations

    if out is None and export_format != "opencv":
        raise Failure("--export says how to write --out; give --out FILE too")
    check_pair_format(export_format)
    result, refined = wand_session_calibrations(session, method, progress)
    written = export_pair(result, export_format, out) if out is not None else []
    return result, refined, written, pair_skew_summary(SessionDirectory(session).wand_frames())
