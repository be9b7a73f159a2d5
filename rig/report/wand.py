"""The wand report, built from ``wand_calibration.json`` and ``wand_observations.npz`` (the
labelled markers of every frame pair and the bundle adjustment's residuals), so
``rig report SESSION`` rebuilds it without calibrating again."""

from __future__ import annotations

import html
import io
from pathlib import Path

import numpy as np

from calib.wand.calibration import wand_ends_mm
from rig.records import SessionDirectory, SessionError, WandResult
from rig.report import page, wand_figures
from rig.storage import write_bytes_atomic

WAND_OBSERVATIONS_FILE = "wand_observations.npz"


def save_wand_observations(
    root: Path, left: np.ndarray, right: np.ndarray, residual: np.ndarray, residual_camera: np.ndarray, observed: np.ndarray
) -> None:
    """The labelled (N, 3, 2) markers of both cameras (NaN where unseen) and every residual
    of the adjustment with its camera (0 left, 1 right) and observed pixel."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, left=left, right=right, residual=residual, residual_camera=residual_camera, observed=observed)
    write_bytes_atomic(root / WAND_OBSERVATIONS_FILE, buffer.getvalue())


def _arrays(result: WandResult) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    K_left, K_right, R, T = (np.asarray(m, float) for m in (result.K_left, result.K_right, result.R, result.T_mm))
    return K_left, K_right, R, T, np.asarray(result.distortion_left, float), np.asarray(result.distortion_right, float)


def verdict(result: WandResult, lengths_mm: np.ndarray, camera_rms_px: dict[str, float]) -> str:
    baseline = float(np.linalg.norm(result.T_mm))
    if result.rms_reprojection_px is None:
        fit = f"no reprojection residuals (the {result.method.value} method alone; --method ba gives them)"
    else:
        per_camera = ", ".join(f"{side} {rms:.3f}" for side, rms in camera_rms_px.items())
        fit = f"RMS {result.rms_reprojection_px:.3f} px ({per_camera})"
    return (
        f"{fit} over {result.frames_used} of {result.frames} frame pairs; wand score {result.wand_score:.3f}%"
        f" (the bar reconstructs as {np.mean(lengths_mm):.2f} +/- {np.std(lengths_mm):.2f} mm against {result.bar_length_mm:g} mm);"
        f" baseline {baseline:.1f} mm"
    )


def build_wand_report(session: SessionDirectory) -> Path:
    """Write ``report.html`` and ``report/*.png`` into a calibrated wand session."""
    result_path = session.root / "wand_calibration.json"
    observations_path = session.root / WAND_OBSERVATIONS_FILE
    if not result_path.exists() or not observations_path.exists():
        raise SessionError(f"{session.root} has no wand calibration; run 'rig wand calibrate {session.root}' first")
    result = WandResult.load(result_path)
    with np.load(observations_path) as data:
        left, right = data["left"], data["right"]
        residual, camera, observed = data["residual"], data["residual_camera"], data["observed"]
    K_left, K_right, R, T, distortion_left, distortion_right = _arrays(result)
    ends_a, ends_c = wand_ends_mm(K_left, K_right, R, T, left, right, distortion_left, distortion_right)
    lengths = np.linalg.norm(ends_a - ends_c, axis=1)
    camera_rms = {
        side: float(np.sqrt(np.mean(np.sum(residual[camera == index] ** 2, axis=1))))
        for index, side in enumerate(wand_figures.SIDES)
        if np.any(camera == index)
    }
    size = result.image_size
    pictures = {"bar length": wand_figures.bar_lengths(lengths, result.bar_length_mm)}
    if len(residual):
        pictures["reprojection per camera"] = wand_figures.reprojection_per_camera(residual, camera, observed, size)
    pictures["camera pair and wand volume"] = wand_figures.pair_and_volume(K_left, K_right, R, T, size, ends_a, ends_c)
    return page.write(session.root, _page(session.root, result, pictures, verdict(result, lengths, camera_rms)), pictures)


def _page(root: Path, result: WandResult, pictures: dict[str, bytes], verdict_line: str) -> str:
    std = result.std
    K_left, K_right, R, T, distortion_left, distortion_right = _arrays(result)
    rows = []
    for side, K, distortion in (("left", K_left, distortion_left), ("right", K_right, distortion_right)):
        values = {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2], "k1": distortion[0], "k2": distortion[1]}
        for name, value in values.items():
            sigma = std.get(f"{side}.{name}")
            if sigma is not None or name in ("fu", "fv", "u0", "v0"):
                rows.append(
                    (f"{side}.{name}", f"{value:.4f}" if name[0] != "k" else f"{value:.6g}", "" if sigma is None else f"{sigma:.4g}")
                )
    for index, name in enumerate(("tx", "ty", "tz")):
        rows.append((f"{name} (mm)", f"{T[index]:.3f}", "" if std.get(name) is None else f"{std[name]:.4g}"))
    dropped = [(reason, str(count)) for reason, count in sorted(result.markers_dropped.items())]
    body = f"""<p>{html.escape(result.method.value)} calibration of a camera pair, images {result.image_size[0]}x{result.image_size[1]},
wand {result.bar_length_mm:g} mm, software {html.escape(result.software_version)}.
A point X in the left camera's frame is R X + T in the right camera's frame.</p>
<h2>Parameters</h2>
{page.table(("parameter", "estimate", "1-sigma"), rows)}
<p>R = {html.escape(np.array2string(R, precision=6, suppress_small=True))}</p>
<h2>Largest correlations</h2>
{page.correlation_table(result.parameter_names, result.covariance)}
<h2>Frames without all three markers</h2>
{page.table(("camera: why", "frames"), dropped)}
"""
    return page.document(f"Wand calibration of {root}", verdict_line, body, pictures)
