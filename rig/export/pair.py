"""One writer and one reader for each format a wand's camera pair is exported in: the OpenCV
stereo YAML (K1 D1 K2 D2 R T, mm, as ``cv2.stereoCalibrate`` users keep them), ROS
camera_info per camera (rectified as ``cv2.stereoRectify`` does), a Kalibr camchain (cam1's
``T_cn_cnm1`` in metres) and the whole record as JSON."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calib.camera import CameraModel
from rig.export.formats import (
    ExportError,
    ExportFormat,
    camera_info,
    camera_info_model,
    file_storage_nodes,
    floats,
    kalibr_camera,
    kalibr_model,
    read_yaml,
    write_yaml,
)
from rig.records import WandResult
from rig.storage import write_file_storage_atomic

PAIR_FORMATS = (ExportFormat.OPENCV, ExportFormat.ROS, ExportFormat.KALIBR, ExportFormat.JSON)
SIDES = ("left", "right")  # what the pair's files and topics call cameras 0 and 1


@dataclass(frozen=True)
class PairModel:
    """Two cameras and the second's pose: a point X in camera 0's frame is R X + T_mm in camera 1's."""

    cameras: tuple[CameraModel, CameraModel]
    R: np.ndarray
    T_mm: np.ndarray


def pair_model(result: WandResult) -> PairModel:
    if len(result.cameras) != 2:
        raise ExportError(f"the pair formats hold two cameras; this calibration has {len(result.cameras)}: export it as json")
    first, second = result.cameras
    return PairModel((first.model(), second.model()), np.asarray(second.R, float), np.asarray(second.T_mm, float))


def check_pair_format(fmt: ExportFormat | str) -> ExportFormat:
    try:
        chosen = ExportFormat(fmt)
    except ValueError:
        raise ExportError(f"--export must be one of {', '.join(f.value for f in PAIR_FORMATS)}, got {fmt!r}") from None
    if chosen not in PAIR_FORMATS:
        raise ExportError(f"a camera pair exports as {', '.join(f.value for f in PAIR_FORMATS)}, not {chosen.value}")
    return chosen


def ros_files(path: Path) -> list[Path]:
    return [path.with_name(f"{path.stem}_{side}{path.suffix or '.yaml'}") for side in SIDES]


def export_pair(result: WandResult, fmt: ExportFormat | str, path: str | os.PathLike[str], camera_name: str = "stereo") -> list[Path]:
    """Write a calibrated pair for another tool; returns the files written (``ros`` writes
    ``<stem>_left.yaml`` and ``<stem>_right.yaml``)."""
    fmt, target = check_pair_format(fmt), Path(path)
    if fmt is ExportFormat.JSON:
        result.save(target)
        return [target]
    pair = pair_model(result)
    (first, second), R, T = pair.cameras, pair.R, pair.T_mm
    if fmt is ExportFormat.OPENCV:
        write_file_storage_atomic(
            target,
            {
                "image_width": int(first.image_size[0]),
                "image_height": int(first.image_size[1]),
                "K1": first.K,
                "K2": second.K,
                "R": R,
                "D1": first.lens_coefficients.reshape(1, 5),
                "D2": second.lens_coefficients.reshape(1, 5),
                "T": T.reshape(3, 1),
            },
        )
        return [target]
    if fmt is ExportFormat.KALIBR:
        transform = np.eye(4)
        transform[:3, :3], transform[:3, 3] = R, T / 1000.0
        chain = {
            f"cam{index}": kalibr_camera(camera.image_size, camera.K, camera.lens_coefficients, f"/{camera_name}/{side}/image_raw")
            for index, (side, camera) in enumerate(zip(SIDES, pair.cameras, strict=True))
        }
        chain["cam1"]["T_cn_cnm1"] = [floats(row) for row in transform]
        write_yaml(target, chain)
        return [target]
    width, height = first.image_size
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        first.K, first.lens_coefficients, second.K, second.lens_coefficients, (width, height), R, T.reshape(3, 1), alpha=0
    )
    files = ros_files(target)
    for file, side, camera, rectification, projection in zip(files, SIDES, pair.cameras, (R1, R2), (P1, P2), strict=True):
        write_yaml(
            file, camera_info(camera.image_size, f"{camera_name}/{side}", camera.K, camera.lens_coefficients, rectification, projection)
        )
    return files


def read_pair(path: str | os.PathLike[str], fmt: ExportFormat | str) -> PairModel:
    """A pair as ``export_pair`` wrote it in ``fmt`` (for ros, the path it was given)."""
    fmt, source = check_pair_format(fmt), Path(path)
    try:
        if fmt is ExportFormat.JSON:
            return pair_model(WandResult.load(source))
        if fmt is ExportFormat.OPENCV:
            return read_opencv_pair(source)
        if fmt is ExportFormat.KALIBR:
            return read_kalibr_pair(source)
        return read_ros_pair(source)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
        raise ExportError(f"{source} is not a complete {fmt.value} camera pair ({type(error).__name__}: {error})") from None


def read_opencv_pair(source: Path) -> PairModel:
    nodes = file_storage_nodes(source, ("image_width", "image_height", "K1", "D1", "K2", "D2", "R", "T"))
    if any(nodes[name] is None for name in nodes):
        raise ExportError(f"{source} is FileStorage YAML without all of image_width, image_height, K1, D1, K2, D2, R and T")
    size = (int(nodes["image_width"]), int(nodes["image_height"]))
    cameras = tuple(
        CameraModel(np.asarray(nodes[K], float), np.ravel(nodes[D]).astype(float), size) for K, D in (("K1", "D1"), ("K2", "D2"))
    )
    return PairModel((cameras[0], cameras[1]), np.asarray(nodes["R"], float), np.ravel(nodes["T"]).astype(float))


def read_kalibr_pair(source: Path) -> PairModel:
    chain = read_yaml(source)
    if not isinstance(chain, dict) or "cam0" not in chain or "cam1" not in chain:
        raise ExportError(f"{source} is not a Kalibr camchain of two cameras (cam0, cam1)")
    transform = np.asarray(chain["cam1"]["T_cn_cnm1"], float).reshape(4, 4)
    return PairModel(
        (kalibr_model(chain["cam0"], source), kalibr_model(chain["cam1"], source)), transform[:3, :3], 1000.0 * transform[:3, 3]
    )


def read_ros_pair(source: Path) -> PairModel:
    """Both camera_info files; the pose from their rectification: R_i rotates camera i into
    the rectified frame, and camera 1's rectified frame is camera 0's moved by (P2[0,3] / fx, 0, 0)."""
    infos = [read_yaml(file) for file in ros_files(source)]
    first, second = (camera_info_model(info, file) for info, file in zip(infos, ros_files(source), strict=True))
    R1, R2 = (np.reshape(np.asarray(info["rectification_matrix"]["data"], float), (3, 3)) for info in infos)
    P2 = np.reshape(np.asarray(infos[1]["projection_matrix"]["data"], float), (3, 4))
    shift = np.array([P2[0, 3] / P2[0, 0], P2[1, 3] / P2[1, 1], P2[2, 3]])
    return PairModel((first, second), R2.T @ R1, R2.T @ shift)
