"""The wand report, built from ``wand_calibration.json`` and ``wand_observations.npz`` (the
labelled markers in every camera's view of every frame and the bundle adjustment's residuals), so
``rig report SESSION`` rebuilds it without calibrating again."""

from __future__ import annotations

import html
import io
from pathlib import Path
from typing import Any

import numpy as np

from calib.wand.calibration import wand_ends_mm
from rig.records import SessionDirectory, SessionError, WandResult
from rig.report import page, wand_figures
from rig.report.wand_figures import SIDES
from rig.storage import write_bytes_atomic

WAND_OBSERVATIONS_FILE = "wand_observations.npz"


def save_wand_observations(
    root: Path, views: list[np.ndarray], residual: np.ndarray, residual_camera: np.ndarray, observed: np.ndarray
) -> None:
    """The labelled (N, 3, 2) markers in each camera's view (NaN where unseen, ``view_<i>``)
    and every residual of the adjustment with its camera and observed pixel."""
    buffer = io.BytesIO()
    arrays: dict[str, Any] = {f"view_{camera}": markers for camera, markers in enumerate(views)}
    arrays.update(residual=residual, residual_camera=residual_camera, observed=observed)
    np.savez_compressed(buffer, **arrays)
    write_bytes_atomic(root / WAND_OBSERVATIONS_FILE, buffer.getvalue())


def load_views(data: Any) -> list[np.ndarray]:
    """The views saved, camera 0 first (a version-1 file named its pair left and right)."""
    if "left" in data.files:
        return [data["left"], data["right"]]
    return [data[f"view_{camera}"] for camera in range(sum(name.startswith("view_") for name in data.files))]


def camera_arrays(result: WandResult) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Each camera's K, R, T (mm) and lens coefficients."""
    cameras = result.cameras
    return (
        [np.asarray(c.K, float) for c in cameras],
        [np.asarray(c.R, float) for c in cameras],
        [np.asarray(c.T_mm, float) for c in cameras],
        [np.asarray(c.distortion, float) for c in cameras],
    )


def camera_name(index: int, cameras: int) -> str:
    """What the report calls camera ``index``: left and right for a pair, as the parameters do."""
    return SIDES[index] if cameras == len(SIDES) else f"camera {index}"


def verdict(result: WandResult, lengths_mm: np.ndarray, camera_rms_px: dict[str, float]) -> str:
    baselines = ", ".join(f"{np.linalg.norm(camera.T_mm):.1f}" for camera in result.cameras[1:])
    if result.rms_reprojection_px is None:
        fit = f"no reprojection residuals (the {result.method.value} method alone; --method ba gives them)"
    else:
        per_camera = ", ".join(f"{side} {rms:.3f}" for side, rms in camera_rms_px.items())
        fit = f"RMS {result.rms_reprojection_px:.3f} px ({per_camera})"
    return (
        f"{fit} over {result.frames_used} of {result.frames} frame {'pairs' if len(result.cameras) == 2 else 'sets'}; wand score {result.wand_score:.3f}%"
        f" (the bar reconstructs as {np.mean(lengths_mm):.2f} +/- {np.std(lengths_mm):.2f} mm against {result.bar_length_mm:g} mm);"
        f" baseline {baselines} mm"
    )


def build_wand_report(session: SessionDirectory) -> Path:
    """Write ``report.html`` and ``report/*.png`` into a calibrated wand session."""
    result_path = session.root / "wand_calibration.json"
    observations_path = session.root / WAND_OBSERVATIONS_FILE
    if not result_path.exists() or not observations_path.exists():
        raise SessionError(f"{session.root} has no wand calibration; run 'rig wand calibrate {session.root}' first")
    result = WandResult.load(result_path)
    with np.load(observations_path) as data:
        views = load_views(data)
        residual, camera, observed = data["residual"], data["residual_camera"], data["observed"]
    K, R, T, distortion = camera_arrays(result)
    ends_a, ends_c = wand_ends_mm(K, R, T, views, distortion)
    lengths = np.linalg.norm(ends_a - ends_c, axis=1)
    names = [camera_name(index, len(result.cameras)) for index in range(len(result.cameras))]
    camera_rms = {
        name: float(np.sqrt(np.mean(np.sum(residual[camera == index] ** 2, axis=1))))
        for index, name in enumerate(names)
        if np.any(camera == index)
    }
    sizes = [c.image_size for c in result.cameras]
    pictures = {"bar length": wand_figures.bar_lengths(lengths, result.bar_length_mm)}
    if len(residual):
        pictures["reprojection per camera"] = wand_figures.reprojection_per_camera(residual, camera, observed, sizes, names)
    pictures["camera pair and wand volume"] = wand_figures.cameras_and_volume(K, R, T, sizes, names, ends_a, ends_c)
    return page.write(session.root, _page(session.root, result, pictures, verdict(result, lengths, camera_rms)), pictures)


def _page(root: Path, result: WandResult, pictures: dict[str, bytes], verdict_line: str) -> str:
    std = result.std
    K, R, T, distortion = camera_arrays(result)
    rows = []
    for index in range(len(result.cameras)):
        side = camera_name(index, len(result.cameras))
        values = {"fu": K[index][0, 0], "fv": K[index][1, 1], "u0": K[index][0, 2], "v0": K[index][1, 2]}
        values.update({"k1": distortion[index][0], "k2": distortion[index][1]})
        for name, value in values.items():
            sigma = std.get(f"{side}.{name}")
            if sigma is not None or name in ("fu", "fv", "u0", "v0"):
                rows.append(
                    (f"{side}.{name}", f"{value:.4f}" if name[0] != "k" else f"{value:.6g}", "" if sigma is None else f"{sigma:.4g}")
                )
    for index in range(1, len(result.cameras)):
        prefix = "" if len(result.cameras) == len(SIDES) else f"camera {index} "
        for axis, name in enumerate(("tx", "ty", "tz")):
            sigma = std.get(name) if index == 1 else None
            rows.append((f"{prefix}{name} (mm)", f"{T[index][axis]:.3f}", "" if sigma is None else f"{sigma:.4g}"))
    dropped = [(reason, str(count)) for reason, count in sorted(result.markers_dropped.items())]
    sizes = ", ".join(f"{c.image_size[0]}x{c.image_size[1]}" for c in result.cameras)
    rotations = "".join(
        f"<p>R of {html.escape(camera_name(index, len(result.cameras)))} = {html.escape(np.array2string(R[index], precision=6, suppress_small=True))}</p>\n"
        for index in range(1, len(result.cameras))
    )
    body = f"""<p>{html.escape(result.method.value)} calibration of {len(result.cameras)} cameras, images {sizes},
wand {result.bar_length_mm:g} mm, software {html.escape(result.software_version)}.
A point X in the first camera's frame is R X + T in each other camera's frame.</p>
<h2>Parameters</h2>
{page.table(("parameter", "estimate", "1-sigma"), rows)}
{rotations}<h2>Largest correlations</h2>
{page.correlation_table(result.parameter_names, result.covariance)}
<h2>Frames without all three markers</h2>
{page.table(("camera: why", "frames"), dropped)}
"""
    return page.document(f"Wand calibration of {root}", verdict_line, body, pictures)
