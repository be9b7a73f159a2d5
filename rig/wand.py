"""``rig wand calibrate``: a camera pair's calibration from a wand session's frame pairs
(``rig.acquisition.wand`` records them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib import WandMethod, calibrate_wand
from calib.methods import parse_method
from calib.progress import ProgressCallback, no_progress
from calib.wand.markers import detect_blobs, label_markers
from rig.calibration import read_image
from rig.records import (
    SessionDirectory,
    SessionError,
    WandFrameRecord,
    WandResult,
    require_each_index_once,
)
from rig.report import build_report
from rig.report.wand import save_wand_observations


def pair_skew_summary(records: list[WandFrameRecord]) -> str | None:
    """How far apart the pairs were exposed, in words; None for a session that did not record it."""
    skews = np.array([abs(r.skew_ms) for r in records if r.skew_ms is not None])
    if len(skews) == 0:
        return None
    timebases = {r.skew_timebase for r in records if r.skew_timebase is not None}
    basis = "the cameras' clocks" if timebases == {"device"} else "the host's arrival times (free-running cameras)"
    return f"pair skew by {basis}: median {np.median(skews):.3f} ms, largest {skews.max():.3f} ms"


def calibrate_wand_session(
    root: str | Path, method: WandMethod | str = WandMethod.BA, progress: ProgressCallback = no_progress
) -> WandResult:
    """Detect and label the markers of every pair, calibrate the pair, write
    ``wand_calibration.json`` and the report; ``rig.export.export_pair`` writes it for other tools."""
    method = parse_method(WandMethod, method)
    session = SessionDirectory(root)
    data = session.read_complete("wand")
    assert data.bar_length_mm is not None  # every wand session records it
    views: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    dropped: dict[str, int] = {}
    sizes: set[tuple[int, int]] = set()
    records = session.wand_frames()
    require_each_index_once(session, [r.index for r in records], "frame pairs", "the session is damaged")
    for number, record in enumerate(records):
        progress("finding markers", number, len(records))
        for side, image_name, sha256 in (
            ("left", record.left_image, record.left_sha256),
            ("right", record.right_image, record.right_sha256),
        ):
            image = read_image(session.verify_image(image_name, sha256, f"{side} frame {record.index}"))
            sizes.add((image.shape[1], image.shape[0]))
            labelled, reason = label_markers(detect_blobs(image))
            if labelled is None:
                key = f"{side}: {(reason or 'unlabelled').split(' (')[0]}"
                dropped[key] = dropped.get(key, 0) + 1
                labelled = np.full((3, 2), np.nan)
            views[side].append(labelled)
    if len(sizes) != 1:
        raise SessionError(f"{session.root}: the frames are not all one size ({sorted(sizes)}); the session is damaged")
    size = sizes.pop()
    left, right = np.array(views["left"]), np.array(views["right"])
    result = calibrate_wand(left, right, data.bar_length_mm, size, size, method=method, seed=data.seed or 0, progress=progress)
    calibration = WandResult(
        method=method,
        image_size=size,
        bar_length_mm=data.bar_length_mm,
        K_left=result.K_left.tolist(),
        K_right=result.K_right.tolist(),
        distortion_left=result.distortion_left.tolist(),
        distortion_right=result.distortion_right.tolist(),
        R=result.R.tolist(),
        T_mm=result.T.tolist(),
        std=result.std,
        parameter_names=list(result.parameter_names),
        covariance=result.covariance.tolist() if result.covariance is not None else None,
        wand_score=result.wand_score,
        rms_reprojection_px=float(np.sqrt(np.mean(result.residuals_px**2) * 2)) if len(result.residuals_px) else None,
        frames=len(left),
        frames_used=result.frames_used,
        markers_dropped=dropped,
    )
    calibration.save(session.root / "wand_calibration.json")
    save_wand_observations(session.root, left, right, result.residuals_px, result.residual_camera, result.observed_px)
    build_report(session.root)
    return calibration
