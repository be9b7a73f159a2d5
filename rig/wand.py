"""``rig wand calibrate``: a camera pair's calibration from a wand session's frame pairs
(``rig.acquisition.wand`` records them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib import WandMethod, calibrate_wand
from calib.errors import CalibrationError
from calib.methods import parse_method
from calib.progress import ProgressCallback, no_progress
from calib.wand.calibration import WandCalibration
from calib.wand.markers import detect_blobs, label_markers
from rig.decoding import read_image
from rig.records import (
    SessionDirectory,
    SessionError,
    WandCamera,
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
    """Detect and label the markers in every camera's view of every frame, calibrate the
    cameras, write ``wand_calibration.json`` and the report; ``rig.export.export_pair`` writes
    it for other tools."""
    return wand_session_calibrations(root, method, progress)[0]


def wand_session_calibrations(
    root: str | Path, method: WandMethod | str = WandMethod.BA, progress: ProgressCallback = no_progress
) -> tuple[WandResult, WandResult | None]:
    """``calibrate_wand_session``'s calibration, and for the paper's evolution strategy the
    bundle adjustment of the same markers beside it (not saved: what --method ba would give,
    for the user to see what the strategy's assumptions cost)."""
    method = parse_method(WandMethod, method)
    session = SessionDirectory(root)
    data = session.read_complete("wand")
    assert data.bar_length_mm is not None  # every wand session records it
    bar_length_mm = data.bar_length_mm
    records = session.wand_frames()
    require_each_index_once(session, [r.index for r in records], "frames", "the session is damaged")
    cameras = {len(r.views) for r in records}
    if len(cameras) > 1:
        raise SessionError(f"{session.root}: the frames hold views of {sorted(cameras)} cameras, not one number; the session is damaged")
    count = cameras.pop() if cameras else 2
    views: list[list[np.ndarray]] = [[] for _ in range(count)]
    sizes: list[set[tuple[int, int]]] = [set() for _ in range(count)]
    dropped: dict[str, int] = {}
    for number, record in enumerate(records):
        progress("finding markers", number, len(records))
        for camera, view in enumerate(record.views):
            image = read_image(session.verify_image(view.image, view.sha256, f"camera {camera} frame {record.index}"))
            sizes[camera].add((image.shape[1], image.shape[0]))
            labelled, reason = label_markers(detect_blobs(image))
            if labelled is None:
                key = f"camera {camera}: {(reason or 'unlabelled').split(' (')[0]}"
                dropped[key] = dropped.get(key, 0) + 1
                labelled = np.full((3, 2), np.nan)
            views[camera].append(labelled)
    for camera, seen in enumerate(sizes):
        if len(seen) > 1:
            raise SessionError(f"{session.root}: camera {camera}'s frames are not all one size ({sorted(seen)}); the session is damaged")
    image_sizes = [seen.pop() if seen else (0, 0) for seen in sizes]
    observed = [np.array(frames).reshape(-1, 3, 2) for frames in views]

    def calibrated(result: WandCalibration, as_method: WandMethod) -> WandResult:
        return _record(result, as_method, bar_length_mm, image_sizes, len(records), dropped)

    def saved(result: WandCalibration) -> WandResult:
        calibration = calibrated(result, method)
        calibration.save(session.root / "wand_calibration.json")
        save_wand_observations(session.root, observed, result.residuals_px, result.residual_camera, result.observed_px)
        build_report(session.root)
        return calibration

    # The adjustment starts from the strategy's calibration, so one run gives both: for --method es
    # the strategy's is kept and the adjustment's shown beside it.
    try:
        adjusted = calibrate_wand(observed, bar_length_mm, image_sizes, method=WandMethod.BA, seed=data.seed or 0, progress=progress)
    except CalibrationError:
        if method is WandMethod.ES:  # the strategy's calibration is kept even where the adjustment fails
            saved(calibrate_wand(observed, bar_length_mm, image_sizes, method=method, seed=data.seed or 0, progress=progress))
        raise
    if method is WandMethod.BA:
        return saved(adjusted), None
    assert adjusted.evolved is not None
    return saved(adjusted.evolved), calibrated(adjusted, WandMethod.BA)


def _record(
    result: WandCalibration,
    method: WandMethod,
    bar_length_mm: float,
    image_sizes: list[tuple[int, int]],
    frames: int,
    dropped: dict[str, int],
) -> WandResult:
    return WandResult(
        method=method,
        bar_length_mm=bar_length_mm,
        cameras=[
            WandCamera(image_size=size, K=K.tolist(), distortion=distortion.tolist(), R=R.tolist(), T_mm=T.tolist())
            for size, K, distortion, R, T in zip(image_sizes, result.K, result.distortion, result.R, result.T, strict=True)
        ],
        std=result.std,
        parameter_names=list(result.parameter_names),
        covariance=result.covariance.tolist() if result.covariance is not None else None,
        wand_score=result.wand_score,
        rms_reprojection_px=float(np.sqrt(np.mean(result.residuals_px**2) * 2)) if len(result.residuals_px) else None,
        frames=frames,
        frames_used=result.frames_used,
        markers_dropped=dropped,
    )
