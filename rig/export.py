"""Exports of a calibrated camera in the formats other tools read.

OpenCV's own functions (``projectPoints``, ``undistort``, ``initUndistortRectifyMap``) and
every downstream format here ignore K[0, 1]; a calibration with skew would be read as a
different camera. So every export writes the refit with skew held at 0
(``SelfcalResult.zero_skew``: the bundle adjustment rerun with that constraint, not the skew
dropped) and says what that cost in reprojection RMS. Only the OpenCV export can keep the
skew (``keep_skew``), for code that applies K[0, 1] itself; ``json`` is the whole record.

Pixel conventions: ours, OpenCV's, ROS's, Kalibr's and mrcal's put the centre of the
top-left pixel at (0, 0); COLMAP puts it at (0.5, 0.5), so its principal point is +0.5.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from calib.compare import CameraModel
from rig.errors import RigError
from rig.records import SelfcalResult, WandResult, opencv_coefficients
from rig.storage import write_file_storage_atomic, write_text_atomic


class ExportFormat(str, Enum):
    OPENCV = "opencv"
    ROS = "ros"
    KALIBR = "kalibr"
    COLMAP = "colmap"
    MRCAL = "mrcal"
    JSON = "json"


class ExportError(RigError):
    """An export that cannot be made as asked, with the reason and the fix."""


@dataclass(frozen=True)
class ExportedModel:
    """What an export writes: K (3, 3), distortion (5,) k1 k2 p1 p2 k3, the image size
    (width, height) and a line saying which model it is."""

    K: np.ndarray
    distortion: np.ndarray
    image_size: tuple[int, int]
    note: str


def exported_model(result: SelfcalResult, keep_skew: bool = False) -> ExportedModel:
    """The model an export writes: the zero-skew refit, or the free model with ``keep_skew``."""
    if result.zero_skew is None:
        raise ExportError("exports are made from the refined calibration; run 'rig calibrate SESSION' without --method linear")
    if keep_skew:
        return ExportedModel(
            result.camera_matrix,
            result.distortion_coefficients,
            result.image_size,
            f"skew kept (K[0,1] = {result.skew:.4f} px): only code that applies K[0,1] projects with this model as calibrated",
        )
    refit = result.zero_skew
    return ExportedModel(
        np.asarray(refit.K, float),
        opencv_coefficients(refit.distortion),
        result.image_size,
        f"skew {result.skew:.4f} px held at 0 and the model refitted for consumers that ignore K[0,1]:"
        f" reprojection RMS {refit.rms_reprojection_px:.4f} px ({refit.rms_increase_px:+.4f} px)",
    )


def export(
    result: SelfcalResult, fmt: ExportFormat | str, path: str | os.PathLike[str], keep_skew: bool = False, camera_name: str = "camera"
) -> str:
    """Write ``result`` as ``fmt`` to ``path`` atomically; returns the line describing the model."""
    fmt = check_export_request(fmt, keep_skew)
    if fmt is ExportFormat.JSON:
        result.save(path)
        return "the whole calibration record, with the free model, its covariance and the zero-skew refit"
    model = exported_model(result, keep_skew)
    WRITERS[fmt](model, path, camera_name)
    return model.note


def check_export_request(fmt: ExportFormat | str, keep_skew: bool) -> ExportFormat:
    """The format, or ExportError for one that does not exist or cannot keep the skew (checked
    before a calibration runs, so a typo costs nothing)."""
    try:
        chosen = ExportFormat(fmt)
    except ValueError:
        raise ExportError(f"--export must be one of {', '.join(f.value for f in ExportFormat)}, got {fmt!r}") from None
    if keep_skew and chosen is not ExportFormat.OPENCV:
        raise ExportError(f"{chosen.value} consumers ignore skew, so --keep-skew is only for --export opencv")
    return chosen


def _floats(values: np.ndarray) -> list[float]:
    return [float(v) for v in np.ravel(values)]


def write_opencv(model: ExportedModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """cv2.FileStorage YAML: image_width, image_height, camera_matrix, distortion_coefficients."""
    write_file_storage_atomic(
        path,
        {
            "image_width": int(model.image_size[0]),
            "image_height": int(model.image_size[1]),
            "camera_matrix": model.K,
            "distortion_coefficients": model.distortion.reshape(1, 5),
        },
    )


def _matrix(rows: int, cols: int, values: np.ndarray) -> dict[str, Any]:
    return {"rows": rows, "cols": cols, "data": _floats(values)}


def _write_yaml(path: str | os.PathLike[str], document: dict[str, Any]) -> None:
    write_text_atomic(path, yaml.safe_dump(document, sort_keys=False, default_flow_style=None))


def _camera_info(
    image_size: tuple[int, int], name: str, K: np.ndarray, distortion: np.ndarray, rectification: np.ndarray, projection: np.ndarray
) -> dict[str, Any]:
    """One ROS camera_info document as camera_calibration_parsers writes it (plumb_bob)."""
    return {
        "image_width": int(image_size[0]),
        "image_height": int(image_size[1]),
        "camera_name": name,
        "camera_matrix": _matrix(3, 3, K),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": _matrix(1, 5, distortion),
        "rectification_matrix": _matrix(3, 3, rectification),
        "projection_matrix": _matrix(3, 4, projection),
    }


def _kalibr_camera(image_size: tuple[int, int], K: np.ndarray, distortion: np.ndarray, topic: str) -> dict[str, Any]:
    """One camera of a Kalibr camchain: pinhole intrinsics, radtan distortion."""
    return {
        "camera_model": "pinhole",
        "intrinsics": _floats(K[[0, 1, 0, 1], [0, 1, 2, 2]]),
        "distortion_model": "radtan",
        "distortion_coeffs": _floats(distortion[:4]),
        "resolution": [int(image_size[0]), int(image_size[1])],
        "rostopic": topic,
    }


def write_ros(model: ExportedModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """ROS camera_info YAML. A single camera is not rectified: R is the identity, P = [K | 0]."""
    projection = np.hstack([model.K, np.zeros((3, 1))])
    _write_yaml(path, _camera_info(model.image_size, camera_name, model.K, model.distortion, np.eye(3), projection))


def write_kalibr(model: ExportedModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """Kalibr camchain.yaml with one camera."""
    _write_yaml(path, {"cam0": _kalibr_camera(model.image_size, model.K, model.distortion, f"/{camera_name}/image_raw")})


def write_colmap(model: ExportedModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """COLMAP cameras.txt, OPENCV model (fx fy cx cy k1 k2 p1 p2), principal point +0.5."""
    K = model.K
    params = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *model.distortion[:4]]
    text = (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        f"1 OPENCV {int(model.image_size[0])} {int(model.image_size[1])} " + " ".join(repr(float(p)) for p in params) + "\n"
    )
    write_text_atomic(path, text)


def write_mrcal(model: ExportedModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """mrcal .cameramodel (LENSMODEL_OPENCV4: fx fy cx cy k1 k2 p1 p2), the camera at the reference."""
    K = model.K
    intrinsics = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *model.distortion[:4]]
    text = (
        f"# {camera_name}, written by activecal\n"
        "{\n"
        "    'lensmodel':  'LENSMODEL_OPENCV4',\n"
        f"    'intrinsics': [ {', '.join(repr(float(v)) for v in intrinsics)} ],\n"
        "    'extrinsics': [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0 ],\n"
        f"    'imagersize': [ {int(model.image_size[0])}, {int(model.image_size[1])} ],\n"
        "}\n"
    )
    write_text_atomic(path, text)


PAIR_FORMATS = (ExportFormat.OPENCV, ExportFormat.ROS, ExportFormat.KALIBR, ExportFormat.JSON)


def check_pair_format(fmt: ExportFormat | str) -> ExportFormat:
    chosen = check_export_request(fmt, keep_skew=False)
    if chosen not in PAIR_FORMATS:
        raise ExportError(f"a camera pair exports as {', '.join(f.value for f in PAIR_FORMATS)}, not {chosen.value}")
    return chosen


def export_pair(result: WandResult, fmt: ExportFormat | str, path: str | os.PathLike[str], camera_name: str = "stereo") -> list[Path]:
    """Write a calibrated pair for another tool; returns the files written. ``ros`` writes
    ``<stem>_left.yaml`` and ``<stem>_right.yaml`` (camera_info with the rectification of
    ``cv2.stereoRectify``), ``kalibr`` one camchain with cam0 and cam1 (T_cn_cnm1 in metres),
    ``opencv`` K1 D1 K2 D2 R T (mm) as ``cv2.stereoCalibrate`` users keep them."""
    fmt = check_pair_format(fmt)
    target = Path(path)
    K1, K2, R = (np.asarray(m, float) for m in (result.K_left, result.K_right, result.R))
    D1, D2 = (np.array([*d, 0.0, 0.0, 0.0]) for d in (result.distortion_left, result.distortion_right))
    T = np.asarray(result.T_mm, float)
    width, height = int(result.image_size[0]), int(result.image_size[1])
    if fmt is ExportFormat.JSON:
        result.save(target)
        return [target]
    if fmt is ExportFormat.OPENCV:
        write_file_storage_atomic(
            target,
            {
                "image_width": width,
                "image_height": height,
                "K1": K1,
                "K2": K2,
                "R": R,
                "D1": D1.reshape(1, 5),
                "D2": D2.reshape(1, 5),
                "T": T.reshape(3, 1),
            },
        )
        return [target]
    if fmt is ExportFormat.KALIBR:
        transform = np.eye(4)
        transform[:3, :3], transform[:3, 3] = R, T / 1000.0
        cameras = {
            f"cam{index}": _kalibr_camera(result.image_size, K, D, f"/{camera_name}/{side}/image_raw")
            for index, (side, K, D) in enumerate((("left", K1, D1), ("right", K2, D2)))
        }
        cameras["cam1"]["T_cn_cnm1"] = [_floats(row) for row in transform]
        _write_yaml(target, cameras)
        return [target]
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (width, height), R, T.reshape(3, 1), alpha=0)
    written = []
    for side, K, D, rectification, projection in (("left", K1, D1, R1, P1), ("right", K2, D2, R2, P2)):
        file = target.with_name(f"{target.stem}_{side}{target.suffix or '.yaml'}")
        _write_yaml(file, _camera_info(result.image_size, f"{camera_name}/{side}", K, D, rectification, projection))
        written.append(file)
    return written


def load_camera_model(path: str | os.PathLike[str]) -> tuple[CameraModel, str]:
    """A calibrated camera from a session directory, a calibration JSON, or an OpenCV or ROS
    YAML export (these carry no covariance); with a line saying what was read."""
    source = Path(path)
    if source.is_dir():
        source = source / "calibration.json"
        if not source.exists():
            raise ExportError(f"{path} has no calibration.json; run 'rig calibrate {path}' first")
    if not source.exists():
        raise ExportError(f"{source} does not exist; give a session directory, a calibration JSON or an OpenCV/ROS YAML")
    if source.suffix == ".json":
        result = SelfcalResult.load(source)
        return result.camera_model(), f"{source} ({result.method.value}, with its covariance)"
    text = source.read_text(errors="replace")
    if text.startswith("%YAML"):
        storage = cv2.FileStorage(str(source), cv2.FILE_STORAGE_READ)
        K, distortion = storage.getNode("camera_matrix").mat(), storage.getNode("distortion_coefficients").mat()
        size = (int(storage.getNode("image_width").real()), int(storage.getNode("image_height").real()))
        storage.release()
        if K is None or distortion is None:
            raise ExportError(f"{source} is FileStorage YAML without camera_matrix and distortion_coefficients")
        return CameraModel(K, np.ravel(distortion)[:4], size), f"{source} (OpenCV YAML, no covariance)"
    info = yaml.safe_load(text)
    if not isinstance(info, dict) or "camera_matrix" not in info:
        raise ExportError(f"{source} is neither a calibration JSON nor an OpenCV or ROS camera YAML")
    K = np.reshape(info["camera_matrix"]["data"], (3, 3))
    distortion = np.ravel(info["distortion_coefficients"]["data"])[:4]
    return CameraModel(K, distortion, (int(info["image_width"]), int(info["image_height"]))), f"{source} (ROS camera_info, no covariance)"


WRITERS = {
    ExportFormat.OPENCV: write_opencv,
    ExportFormat.ROS: write_ros,
    ExportFormat.KALIBR: write_kalibr,
    ExportFormat.COLMAP: write_colmap,
    ExportFormat.MRCAL: write_mrcal,
}
