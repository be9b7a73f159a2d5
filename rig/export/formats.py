"""One writer and one reader for each format a single camera is exported in.

Pixel conventions: ours, OpenCV's, ROS's, Kalibr's and mrcal's put the centre of the
top-left pixel at (0, 0); COLMAP puts it at (0.5, 0.5), so its principal point is +0.5.
Every format but ``json`` carries K without skew (a reader's K[0, 1] is what the file says,
0 for all but the OpenCV YAML) and k1 k2 p1 p2 (OpenCV's and ROS's also k3).
"""

from __future__ import annotations

import ast
import os
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from calib.camera import CameraModel, camera_matrix
from rig.errors import RigError
from rig.storage import write_file_storage_atomic, write_text_atomic


class ExportFormat(str, Enum):
    OPENCV = "opencv"
    ROS = "ros"
    KALIBR = "kalibr"
    COLMAP = "colmap"
    MRCAL = "mrcal"
    JSON = "json"


class ExportError(RigError):
    """An export that cannot be made or read as asked, with the reason and the fix."""


def floats(values: np.ndarray) -> list[float]:
    return [float(v) for v in np.ravel(values)]


def write_yaml(path: str | os.PathLike[str], document: dict[str, Any]) -> None:
    write_text_atomic(path, yaml.safe_dump(document, sort_keys=False, default_flow_style=None))


def read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text(errors="replace"))
    except yaml.YAMLError as error:
        raise ExportError(f"{path} is not YAML ({str(error).splitlines()[0]})") from None


# -- OpenCV FileStorage --------------------------------------------------------------


def write_opencv(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """cv2.FileStorage YAML: image_width, image_height, camera_matrix, distortion_coefficients."""
    write_file_storage_atomic(
        path,
        {
            "image_width": int(model.image_size[0]),
            "image_height": int(model.image_size[1]),
            "camera_matrix": model.K,
            "distortion_coefficients": model.lens_coefficients.reshape(1, 5),
        },
    )


def file_storage_nodes(path: Path, names: tuple[str, ...]) -> dict[str, Any]:
    """The named nodes of an OpenCV FileStorage file: matrices as arrays, numbers as floats."""
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        raise ExportError(f"{path} is not OpenCV FileStorage YAML OpenCV can read") from None
    try:
        found: dict[str, Any] = {}
        for name in names:
            node = storage.getNode(name)
            found[name] = node.mat() if node.isMap() or node.isSeq() else (node.real() if node.isReal() or node.isInt() else None)
        return found
    finally:
        storage.release()


def read_opencv(path: Path) -> CameraModel:
    nodes = file_storage_nodes(path, ("camera_matrix", "distortion_coefficients", "image_width", "image_height"))
    K, distortion = nodes["camera_matrix"], nodes["distortion_coefficients"]
    if K is None or distortion is None or np.shape(K) != (3, 3) or nodes["image_width"] is None:
        raise ExportError(f"{path} is FileStorage YAML without camera_matrix, distortion_coefficients and the image size")
    return CameraModel(np.asarray(K, float), np.ravel(distortion).astype(float), (int(nodes["image_width"]), int(nodes["image_height"])))


# -- ROS camera_info -------------------------------------------------------------------


def matrix_node(rows: int, cols: int, values: np.ndarray) -> dict[str, Any]:
    return {"rows": rows, "cols": cols, "data": floats(values)}


def camera_info(
    image_size: tuple[int, int], name: str, K: np.ndarray, distortion: np.ndarray, rectification: np.ndarray, projection: np.ndarray
) -> dict[str, Any]:
    """One ROS camera_info document as camera_calibration_parsers writes it (plumb_bob)."""
    return {
        "image_width": int(image_size[0]),
        "image_height": int(image_size[1]),
        "camera_name": name,
        "camera_matrix": matrix_node(3, 3, K),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": matrix_node(1, 5, distortion),
        "rectification_matrix": matrix_node(3, 3, rectification),
        "projection_matrix": matrix_node(3, 4, projection),
    }


def write_ros(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """ROS camera_info YAML. A single camera is not rectified: R is the identity, P = [K | 0]."""
    projection = np.hstack([model.K, np.zeros((3, 1))])
    write_yaml(path, camera_info(model.image_size, camera_name, model.K, model.lens_coefficients, np.eye(3), projection))


def camera_info_model(info: Any, path: Path) -> CameraModel:
    """The camera of a camera_info document (its rectification and projection are the reader's)."""
    if not isinstance(info, dict) or info.get("distortion_model", "plumb_bob") != "plumb_bob":
        raise ExportError(f"{path} is not a ROS camera_info YAML with the plumb_bob model")
    K = np.reshape(np.asarray(info["camera_matrix"]["data"], float), (3, 3))
    return CameraModel(K, np.asarray(info["distortion_coefficients"]["data"], float), (int(info["image_width"]), int(info["image_height"])))


def read_ros(path: Path) -> CameraModel:
    return camera_info_model(read_yaml(path), path)


# -- Kalibr camchain -----------------------------------------------------------------


def kalibr_camera(image_size: tuple[int, int], K: np.ndarray, distortion: np.ndarray, topic: str) -> dict[str, Any]:
    """One camera of a Kalibr camchain: pinhole intrinsics, radtan distortion."""
    return {
        "camera_model": "pinhole",
        "intrinsics": floats(K[[0, 1, 0, 1], [0, 1, 2, 2]]),
        "distortion_model": "radtan",
        "distortion_coeffs": floats(np.asarray(distortion)[:4]),
        "resolution": [int(image_size[0]), int(image_size[1])],
        "rostopic": topic,
    }


def kalibr_model(camera: Any, path: Path) -> CameraModel:
    if not isinstance(camera, dict) or camera.get("camera_model") != "pinhole" or camera.get("distortion_model") != "radtan":
        raise ExportError(f"{path}: only Kalibr's pinhole cameras with radtan distortion are read")
    fu, fv, u0, v0 = (float(v) for v in camera["intrinsics"])
    width, height = (int(v) for v in camera["resolution"])
    return CameraModel(camera_matrix(fu, fv, 0.0, u0, v0), np.asarray(camera["distortion_coeffs"], float), (width, height))


def write_kalibr(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """Kalibr camchain.yaml with one camera."""
    write_yaml(path, {"cam0": kalibr_camera(model.image_size, model.K, model.lens_coefficients, f"/{camera_name}/image_raw")})


def read_kalibr(path: Path) -> CameraModel:
    chain = read_yaml(path)
    if not isinstance(chain, dict) or "cam0" not in chain:
        raise ExportError(f"{path} is not a Kalibr camchain (no cam0)")
    return kalibr_model(chain["cam0"], path)


# -- COLMAP cameras.txt --------------------------------------------------------------


def write_colmap(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """COLMAP cameras.txt, OPENCV model (fx fy cx cy k1 k2 p1 p2), principal point +0.5."""
    K = model.K
    params = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *model.lens_coefficients[:4]]
    text = (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        f"1 OPENCV {int(model.image_size[0])} {int(model.image_size[1])} " + " ".join(repr(float(p)) for p in params) + "\n"
    )
    write_text_atomic(path, text)


def read_colmap(path: Path) -> CameraModel:
    """The first camera of a cameras.txt (OPENCV, or PINHOLE without a lens)."""
    lines = [line.split() for line in path.read_text(errors="replace").splitlines() if line.strip() and not line.startswith("#")]
    if not lines or len(lines[0]) < 5:
        raise ExportError(f"{path} is not a COLMAP cameras.txt (no camera line)")
    _, model, width, height, *params = lines[0]
    counts = {"OPENCV": 8, "PINHOLE": 4}
    if model not in counts or len(params) != counts[model]:
        raise ExportError(f"{path}: only COLMAP's OPENCV (8 parameters) and PINHOLE (4) cameras are read, got {model} with {len(params)}")
    fx, fy, cx, cy, *lens = (float(p) for p in params)
    return CameraModel(camera_matrix(fx, fy, 0.0, cx - 0.5, cy - 0.5), np.asarray(lens or [0.0] * 4, float), (int(width), int(height)))


# -- mrcal .cameramodel ----------------------------------------------------------------


def write_mrcal(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """mrcal .cameramodel (LENSMODEL_OPENCV4: fx fy cx cy k1 k2 p1 p2), the camera at the reference."""
    K = model.K
    intrinsics = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *model.lens_coefficients[:4]]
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


def read_mrcal(path: Path) -> CameraModel:
    """A .cameramodel, the Python literal mrcal documents (LENSMODEL_OPENCV4 or PINHOLE)."""
    text = "\n".join(line for line in path.read_text(errors="replace").splitlines() if not line.lstrip().startswith("#"))
    try:
        document = ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        raise ExportError(f"{path} is not an mrcal .cameramodel (not a Python literal)") from None
    if not isinstance(document, dict):
        raise ExportError(f"{path} is not an mrcal .cameramodel (not a dict)")
    counts = {"LENSMODEL_OPENCV4": 8, "LENSMODEL_PINHOLE": 4}
    lens_model, intrinsics = document.get("lensmodel"), document.get("intrinsics", [])
    if lens_model not in counts or len(intrinsics) != counts[lens_model]:
        raise ExportError(f"{path}: only mrcal's LENSMODEL_OPENCV4 and LENSMODEL_PINHOLE are read, got {lens_model}")
    fx, fy, cx, cy, *lens = (float(v) for v in intrinsics)
    width, height = (int(v) for v in document["imagersize"])
    return CameraModel(camera_matrix(fx, fy, 0.0, cx, cy), np.asarray(lens or [0.0] * 4, float), (width, height))


Writer = Callable[[CameraModel, "str | os.PathLike[str]", str], None]
Reader = Callable[[Path], CameraModel]

# Every format but json, which is the whole calibration record (rig.records).
FORMATS: dict[ExportFormat, tuple[Writer, Reader]] = {
    ExportFormat.OPENCV: (write_opencv, read_opencv),
    ExportFormat.ROS: (write_ros, read_ros),
    ExportFormat.KALIBR: (write_kalibr, read_kalibr),
    ExportFormat.COLMAP: (write_colmap, read_colmap),
    ExportFormat.MRCAL: (write_mrcal, read_mrcal),
}


def detect_format(path: Path) -> ExportFormat:
    """Which format a camera file is in, from its name and first lines."""
    if path.suffix == ".json":
        return ExportFormat.JSON
    if path.suffix == ".cameramodel":
        return ExportFormat.MRCAL
    head = path.read_text(errors="replace")[:4096]
    if head.startswith("%YAML"):
        return ExportFormat.OPENCV
    data = [line.split() for line in head.splitlines() if line.strip() and not line.startswith("#")]
    if head.startswith("# Camera list") or (data and len(data[0]) > 1 and data[0][1] in ("OPENCV", "PINHOLE")):
        return ExportFormat.COLMAP
    if "lensmodel" in head:
        return ExportFormat.MRCAL
    if "cam0:" in head:
        return ExportFormat.KALIBR
    if "camera_matrix" in head:
        return ExportFormat.ROS
    raise ExportError(
        f"{path} is not a camera file read here: give a session directory, a calibration JSON, or an OpenCV, ROS, Kalibr,"
        " COLMAP or mrcal export"
    )
