"""One writer and one reader for each format a single camera is exported in.

Pixel conventions: ours, OpenCV's, ROS's, Kalibr's and mrcal's put the centre of the
top-left pixel at (0, 0); COLMAP puts it at (0.5, 0.5), so its principal point is +0.5.
Every format but ``json`` carries K without skew (a reader's K[0, 1] is what the file says,
0 for all but the OpenCV YAML). Each carries the lens families it has a name for
(``CARRIES``), in the smallest of its forms that holds the camera's coefficients; a camera
whose lens a format cannot carry is refused by name, with the formats that can.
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


# A camera's lens family: the smallest form that holds its coefficients (opencv4: k1 k2 p1 p2;
# opencv5: and k3; opencv8: the rational k4-k6; opencv12: the thin prism s1-s4; fisheye).
LENS_FAMILIES = ("opencv4", "opencv5", "opencv8", "opencv12", "fisheye")


def lens_family(model: CameraModel) -> str:
    if model.lens_model == "fisheye":
        return "fisheye"
    coefficients = model.lens_coefficients
    for count in (4, 5, 8, 12):
        if not np.any(coefficients[count:]):
            return f"opencv{count}"
    raise AssertionError("an opencv lens has at most 12 coefficients")


def opencv_form(model: CameraModel, count: int) -> np.ndarray:
    """The camera's opencv coefficients as exactly ``count`` (its family fits in them)."""
    coefficients = model.lens_coefficients
    return np.concatenate([coefficients, np.zeros(max(0, count - len(coefficients)))])[:count]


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
    """cv2.FileStorage YAML: image_width, image_height, camera_matrix, distortion_coefficients
    (1 x 5, 8 or 12, as cv2.projectPoints takes them; a fisheye lens's 1 x 4, as
    cv2.fisheye takes them, with ``distortion_model: fisheye``)."""
    entries: dict[str, Any] = {
        "image_width": int(model.image_size[0]),
        "image_height": int(model.image_size[1]),
        "camera_matrix": model.K,
    }
    family = lens_family(model)
    if family == "fisheye":
        entries.update(distortion_model="fisheye", distortion_coefficients=model.lens_coefficients.reshape(1, 4))
    else:
        count = max(5, int(family.removeprefix("opencv")))
        entries["distortion_coefficients"] = opencv_form(model, count).reshape(1, count)
    write_file_storage_atomic(path, entries)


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
            if node.isString():
                found[name] = node.string()
            else:
                found[name] = node.mat() if node.isMap() or node.isSeq() else (node.real() if node.isReal() or node.isInt() else None)
        return found
    finally:
        storage.release()


def read_opencv(path: Path) -> CameraModel:
    nodes = file_storage_nodes(path, ("camera_matrix", "distortion_coefficients", "image_width", "image_height", "distortion_model"))
    K, distortion = nodes["camera_matrix"], nodes["distortion_coefficients"]
    if K is None or distortion is None or np.shape(K) != (3, 3) or nodes["image_width"] is None:
        raise ExportError(f"{path} is FileStorage YAML without camera_matrix, distortion_coefficients and the image size")
    lens_model = "fisheye" if nodes["distortion_model"] == "fisheye" else "opencv"
    size = (int(nodes["image_width"]), int(nodes["image_height"]))
    return CameraModel(np.asarray(K, float), np.ravel(distortion).astype(float), size, lens_model=lens_model)


# -- ROS camera_info -------------------------------------------------------------------


def matrix_node(rows: int, cols: int, values: np.ndarray) -> dict[str, Any]:
    return {"rows": rows, "cols": cols, "data": floats(values)}


# ROS's names for the lens families it has (sensor_msgs/distortion_models.h), and how many coefficients each takes.
ROS_MODELS = {
    "opencv4": ("plumb_bob", 5),
    "opencv5": ("plumb_bob", 5),
    "opencv8": ("rational_polynomial", 8),
    "fisheye": ("equidistant", 4),
}


def camera_info(
    image_size: tuple[int, int],
    name: str,
    K: np.ndarray,
    distortion: np.ndarray,
    rectification: np.ndarray,
    projection: np.ndarray,
    distortion_model: str = "plumb_bob",
) -> dict[str, Any]:
    """One ROS camera_info document as camera_calibration_parsers writes it."""
    return {
        "image_width": int(image_size[0]),
        "image_height": int(image_size[1]),
        "camera_name": name,
        "camera_matrix": matrix_node(3, 3, K),
        "distortion_model": distortion_model,
        "distortion_coefficients": matrix_node(1, len(distortion), distortion),
        "rectification_matrix": matrix_node(3, 3, rectification),
        "projection_matrix": matrix_node(3, 4, projection),
    }


def write_ros(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """ROS camera_info YAML. A single camera is not rectified: R is the identity, P = [K | 0]."""
    projection = np.hstack([model.K, np.zeros((3, 1))])
    name, count = ROS_MODELS[lens_family(model)]
    coefficients = model.lens_coefficients if name == "equidistant" else opencv_form(model, count)
    write_yaml(path, camera_info(model.image_size, camera_name, model.K, coefficients, np.eye(3), projection, name))


def camera_info_model(info: Any, path: Path) -> CameraModel:
    """The camera of a camera_info document (its rectification and projection are the reader's)."""
    known = {name for name, _ in ROS_MODELS.values()}
    if not isinstance(info, dict) or info.get("distortion_model", "plumb_bob") not in known:
        raise ExportError(f"{path} is not a ROS camera_info YAML with one of the models {', '.join(sorted(known))}")
    K = np.reshape(np.asarray(info["camera_matrix"]["data"], float), (3, 3))
    lens_model = "fisheye" if info.get("distortion_model") == "equidistant" else "opencv"
    size = (int(info["image_width"]), int(info["image_height"]))
    return CameraModel(K, np.asarray(info["distortion_coefficients"]["data"], float), size, lens_model=lens_model)


def read_ros(path: Path) -> CameraModel:
    return camera_info_model(read_yaml(path), path)


# -- Kalibr camchain -----------------------------------------------------------------


def kalibr_camera(image_size: tuple[int, int], K: np.ndarray, distortion: np.ndarray, topic: str, fisheye: bool = False) -> dict[str, Any]:
    """One camera of a Kalibr camchain: pinhole intrinsics, radtan distortion (k1 k2 p1 p2)
    or, for a fisheye lens, equidistant (Kalibr's name for Kannala-Brandt's k1..k4)."""
    return {
        "camera_model": "pinhole",
        "intrinsics": floats(K[[0, 1, 0, 1], [0, 1, 2, 2]]),
        "distortion_model": "equidistant" if fisheye else "radtan",
        "distortion_coeffs": floats(np.asarray(distortion)[:4]),
        "resolution": [int(image_size[0]), int(image_size[1])],
        "rostopic": topic,
    }


def kalibr_model(camera: Any, path: Path) -> CameraModel:
    models = ("radtan", "equidistant")
    if not isinstance(camera, dict) or camera.get("camera_model") != "pinhole" or camera.get("distortion_model") not in models:
        raise ExportError(f"{path}: only Kalibr's pinhole cameras with radtan or equidistant distortion are read")
    fu, fv, u0, v0 = (float(v) for v in camera["intrinsics"])
    width, height = (int(v) for v in camera["resolution"])
    lens_model = "fisheye" if camera["distortion_model"] == "equidistant" else "opencv"
    return CameraModel(
        camera_matrix(fu, fv, 0.0, u0, v0), np.asarray(camera["distortion_coeffs"], float), (width, height), lens_model=lens_model
    )


def write_kalibr(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """Kalibr camchain.yaml with one camera."""
    fisheye = lens_family(model) == "fisheye"
    coefficients = model.lens_coefficients if fisheye else opencv_form(model, 4)
    write_yaml(path, {"cam0": kalibr_camera(model.image_size, model.K, coefficients, f"/{camera_name}/image_raw", fisheye)})


def read_kalibr(path: Path) -> CameraModel:
    chain = read_yaml(path)
    if not isinstance(chain, dict) or "cam0" not in chain:
        raise ExportError(f"{path} is not a Kalibr camchain (no cam0)")
    return kalibr_model(chain["cam0"], path)


# -- COLMAP cameras.txt --------------------------------------------------------------


# COLMAP's camera models for the lens families it has, and their lens parameters.
COLMAP_MODELS = {"opencv4": ("OPENCV", 4), "opencv5": ("FULL_OPENCV", 8), "opencv8": ("FULL_OPENCV", 8), "fisheye": ("OPENCV_FISHEYE", 4)}


def write_colmap(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """COLMAP cameras.txt: OPENCV (fx fy cx cy k1 k2 p1 p2), FULL_OPENCV (and k3 k4 k5 k6) or
    OPENCV_FISHEYE (fx fy cx cy k1 k2 k3 k4); principal point +0.5."""
    K = model.K
    name, count = COLMAP_MODELS[lens_family(model)]
    lens = model.lens_coefficients if name == "OPENCV_FISHEYE" else opencv_form(model, count)
    params = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *lens]
    text = (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        f"1 {name} {int(model.image_size[0])} {int(model.image_size[1])} " + " ".join(repr(float(p)) for p in params) + "\n"
    )
    write_text_atomic(path, text)


def read_colmap(path: Path) -> CameraModel:
    """The first camera of a cameras.txt (OPENCV, FULL_OPENCV, OPENCV_FISHEYE, or PINHOLE without a lens)."""
    lines = [line.split() for line in path.read_text(errors="replace").splitlines() if line.strip() and not line.startswith("#")]
    if not lines or len(lines[0]) < 5:
        raise ExportError(f"{path} is not a COLMAP cameras.txt (no camera line)")
    _, model, width, height, *params = lines[0]
    counts = {"OPENCV": 8, "FULL_OPENCV": 12, "OPENCV_FISHEYE": 8, "PINHOLE": 4}
    if model not in counts or len(params) != counts[model]:
        listed = ", ".join(f"{name} ({count} parameters)" for name, count in counts.items())
        raise ExportError(f"{path}: only COLMAP's {listed} cameras are read, got {model} with {len(params)}")
    fx, fy, cx, cy, *lens = (float(p) for p in params)
    lens_model = "fisheye" if model == "OPENCV_FISHEYE" else "opencv"
    K = camera_matrix(fx, fy, 0.0, cx - 0.5, cy - 0.5)
    return CameraModel(K, np.asarray(lens or [0.0] * 4, float), (int(width), int(height)), lens_model=lens_model)


# -- mrcal .cameramodel ----------------------------------------------------------------


def write_mrcal(model: CameraModel, path: str | os.PathLike[str], camera_name: str) -> None:
    """mrcal .cameramodel (LENSMODEL_OPENCV4, 5, 8 or 12: fx fy cx cy and that many of OpenCV's
    coefficients), the camera at the reference."""
    K = model.K
    count = int(lens_family(model).removeprefix("opencv"))
    intrinsics = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *opencv_form(model, count)]
    text = (
        f"# {camera_name}, written by activecal\n"
        "{\n"
        f"    'lensmodel':  'LENSMODEL_OPENCV{count}',\n"
        f"    'intrinsics': [ {', '.join(repr(float(v)) for v in intrinsics)} ],\n"
        "    'extrinsics': [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0 ],\n"
        f"    'imagersize': [ {int(model.image_size[0])}, {int(model.image_size[1])} ],\n"
        "}\n"
    )
    write_text_atomic(path, text)


def read_mrcal(path: Path) -> CameraModel:
    """A .cameramodel, the Python literal mrcal documents (LENSMODEL_OPENCV4, 5, 8, 12 or PINHOLE)."""
    text = "\n".join(line for line in path.read_text(errors="replace").splitlines() if not line.lstrip().startswith("#"))
    try:
        document = ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        raise ExportError(f"{path} is not an mrcal .cameramodel (not a Python literal)") from None
    if not isinstance(document, dict):
        raise ExportError(f"{path} is not an mrcal .cameramodel (not a dict)")
    counts = {"LENSMODEL_PINHOLE": 4, **{f"LENSMODEL_OPENCV{n}": 4 + n for n in (4, 5, 8, 12)}}
    lens_model, intrinsics = document.get("lensmodel"), document.get("intrinsics", [])
    if lens_model not in counts or len(intrinsics) != counts[lens_model]:
        raise ExportError(f"{path}: only mrcal's {', '.join(counts)} are read, got {lens_model}")
    fx, fy, cx, cy, *lens = (float(v) for v in intrinsics)
    width, height = (int(v) for v in document["imagersize"])
    return CameraModel(camera_matrix(fx, fy, 0.0, cx, cy), np.asarray(lens or [0.0] * 4, float), (width, height))


# The lens families each format carries (json, the whole record, carries what the record holds).
CARRIES: dict[ExportFormat, tuple[str, ...]] = {
    ExportFormat.OPENCV: ("opencv4", "opencv5", "opencv8", "opencv12", "fisheye"),
    ExportFormat.ROS: tuple(ROS_MODELS),
    ExportFormat.KALIBR: ("opencv4", "fisheye"),
    ExportFormat.COLMAP: tuple(COLMAP_MODELS),
    ExportFormat.MRCAL: ("opencv4", "opencv5", "opencv8", "opencv12"),
}
FAMILY_WORDS = {
    "opencv4": "k1 k2 p1 p2",
    "opencv5": "k1 k2 p1 p2 k3",
    "opencv8": "the rational model (k1-k6, p1 p2)",
    "opencv12": "the thin-prism model (k1-k6, p1 p2, s1-s4)",
    "fisheye": "a fisheye lens (Kannala-Brandt k1-k4)",
}


def require_carried(model: CameraModel, fmt: ExportFormat) -> None:
    """ExportError naming the formats that can, for a camera whose lens ``fmt`` cannot carry."""
    family = lens_family(model)
    if family not in CARRIES[fmt]:
        able = [f.value for f, families in CARRIES.items() if family in families]
        raise ExportError(f"{fmt.value} cannot carry {FAMILY_WORDS[family]}; export this camera as {', '.join(able)} or json")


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
