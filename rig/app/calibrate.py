"""``rig calibrate`` and ``rig export``: a session's frames into calibration.json (and an
export), and an existing calibration into another tool's format without recalibrating."""

from __future__ import annotations

import importlib
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from calib.methods import SelfcalMethod
from rig.app.errors import Failure, explain, is_user_error

# The records, the config and the solvers are imported where they are used: ``rig calibrate``
# starts decoding the session's frames (start_decoding) before it imports them, so that the
# second core decodes while the main thread imports.
if TYPE_CHECKING:
    from calib import SequenceCalibration
    from calib.progress import ProgressCallback
    from rig.decoding import DecodedFrames
    from rig.records import SelfcalResult, WandResult


@dataclass(frozen=True)
class ExportRequest:
    """Where and how ``rig calibrate --out`` writes the camera; checked before the calibration
    runs, so a typo costs nothing."""

    out: Path
    format: str
    keep_skew: bool


def export_request(method: SelfcalMethod, out: Path | None, export_format: str, keep_skew: bool) -> ExportRequest | None:
    from rig.export import check_export_request

    if out is None:
        if keep_skew or export_format != "opencv":
            raise Failure("--export and --keep-skew say how to write --out; give --out FILE too")
        return None
    if method is SelfcalMethod.LINEAR:
        raise Failure("exports are made from the refined calibration; drop --method linear to write --out")
    check_export_request(export_format, keep_skew)
    return ExportRequest(out, export_format, keep_skew)


def start_decoding(session: Path) -> DecodedFrames:
    """The session's frames, decoding on a thread of its own from now on: the first thing
    ``rig calibrate`` does, before the second thread of the process (the progress display's)
    and before the imports the decoding overlaps (0.6 s of decoding for a 24-frame session at
    1024^2, beside 0.6 s of importing pydantic, the records and scipy)."""
    from rig.decoding import DecodedFrames
    from rig.memory import share_one_allocator_arena

    share_one_allocator_arena()  # before any thread of the process takes an arena of its own
    decoded = DecodedFrames()
    decoded.prefetch_session(session)
    return decoded


def calibrate(
    session: Path, method: SelfcalMethod, split: bool, config: Path | None, progress: ProgressCallback, decoded: DecodedFrames
) -> tuple[SelfcalResult, SequenceCalibration]:
    """The numbers ``rig calibrate`` prints: the session's calibration and its error budget,
    before anything the numbers do not need (``complete`` follows); with its sequence.
    ``decoded``: start_decoding's."""
    from rig.config import load_config

    chosen = load_config(config) if config is not None else None
    from rig.calibration import calibration_numbers  # which checks the session is a complete self-calibration first

    # The move predictor's solver is first needed after two groups are tracked; its import
    # (0.15 s) runs meanwhile, beside the tracking's OpenCV work, once every module the main
    # thread imports is in place (so the two threads never import one module at once).
    threading.Thread(target=importlib.import_module, args=("scipy.optimize",), name="solver-import", daemon=True).start()
    geometry, lens_model = (chosen.stage.geometry, chosen.calibration.lens_model) if chosen is not None else (None, None)
    return calibration_numbers(session, method, progress, split=split, geometry=geometry, decoded=decoded, lens_model=lens_model)


def complete(
    session: Path, result: SelfcalResult, sequence: SequenceCalibration, request: ExportRequest | None, progress: ProgressCallback
) -> tuple[SelfcalResult, str | None]:
    """The zero-skew refit, calibration.json and the export asked for (no report yet);
    the complete result and the export's note."""
    from rig.calibration import complete_calibration

    result = complete_calibration(session, result, sequence, progress)
    note = None if request is None else export_result(result, request.format, request.out, request.keep_skew)[0]
    return result, note


def write_report(session: Path, sequence: SequenceCalibration, progress: ProgressCallback) -> Path:
    from rig.calibration import write_report

    try:
        return write_report(session, sequence, progress)
    except Exception as error:
        if not is_user_error(error):
            raise
        raise Failure(f"{explain(error)} (the calibration itself is in {session / 'calibration.json'})") from error


def export_result(result: SelfcalResult | WandResult, fmt: str, out: Path, keep_skew: bool = False) -> tuple[str, list[Path]]:
    """Write a calibration for another tool; the line describing what was written, and the files."""
    from rig.export import export, export_pair
    from rig.records import WandResult

    if isinstance(result, WandResult):
        if keep_skew:
            raise Failure("--keep-skew is for one camera's self-calibration; a wand pair's cameras have no skew")
        written = export_pair(result, fmt, out)
        return f"the camera pair ({result.method.value}) as {fmt}", written
    return export(result, fmt, out, keep_skew=keep_skew), [out]


def existing_calibration(session: Path) -> SelfcalResult | WandResult:
    """The calibration a session holds: a wand session's pair or a self-calibration's camera."""
    from rig.records import SelfcalResult, SessionDirectory, WandResult

    directory = SessionDirectory(session)
    kind = directory.read().kind
    name = "wand_calibration.json" if kind == "wand" else "calibration.json"
    path = directory.root / name
    if not path.exists():
        command = "rig wand calibrate" if kind == "wand" else "rig calibrate"
        raise Failure(f"{session} has no {name}; run '{command} {session}' first")
    return WandResult.load(path) if kind == "wand" else SelfcalResult.load(path)


def export_existing(session: Path, fmt: str, out: Path, keep_skew: bool) -> tuple[str, list[Path]]:
    """``rig export``: the session's calibration as ``fmt``, without recalibrating."""
    from rig.export import check_export_request

    check_export_request(fmt, keep_skew=False)
    return export_result(existing_calibration(session), fmt, out, keep_skew)
