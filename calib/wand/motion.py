"""The wand motions that cannot calibrate a camera pair, detected before any solve."""

from __future__ import annotations

import numpy as np

from calib.errors import DegenerateMotionError
from calib.geometry.two_view import fundamental_matrix


def _common_point(starts: np.ndarray, ends: np.ndarray, size: tuple[int, int]) -> tuple[float, np.ndarray]:
    """How nearly every bar image passes through one point (s_min / s_max of the stacked
    lines, in coordinates normalised by the image size), and that point (homogeneous)."""
    scale = 2.0 / max(size)
    centre = np.array([(size[0] - 1) / 2.0, (size[1] - 1) / 2.0])
    a = np.column_stack([(starts - centre) * scale, np.ones(len(starts))])
    c = np.column_stack([(ends - centre) * scale, np.ones(len(ends))])
    lines = np.cross(a, c)
    lines /= np.linalg.norm(lines, axis=1, keepdims=True)
    _, singular, vt = np.linalg.svd(lines)
    point = vt[-1]
    return float(singular[-1] / singular[0]), np.array(
        [point[0] / scale + centre[0] * point[2], point[1] / scale + centre[1] * point[2], point[2]]
    )


def check_wand_motion(
    left: np.ndarray, right: np.ndarray, image_size_left: tuple[int, int], image_size_right: tuple[int, int], tol: float = 0.02
) -> None:
    """Raise DegenerateMotionError for the wand motions that cannot calibrate: a wand whose
    direction never changes (only translated), and the special case of a wand kept
    parallel to the baseline (its images then all pass through the epipoles)."""
    complete = np.isfinite(left).all(axis=(1, 2)) & np.isfinite(right).all(axis=(1, 2))
    left, right = left[complete], right[complete]
    spread_left, point_left = _common_point(left[:, 0], left[:, 2], image_size_left)
    spread_right, _ = _common_point(right[:, 0], right[:, 2], image_size_right)
    if spread_left >= tol or spread_right >= tol:
        return
    F = fundamental_matrix(left.reshape(-1, 2), right.reshape(-1, 2))
    epipole_left = np.linalg.svd(F)[2][-1]
    cosine = abs(epipole_left @ point_left) / (np.linalg.norm(epipole_left) * np.linalg.norm(point_left))
    if cosine > 0.999:
        raise DegenerateMotionError(
            "the wand stayed parallel to the baseline between the cameras (every image of it passes through the"
            " epipoles), which cannot fix the focal length and the principal points; tilt and rotate it while waving"
        )
    raise DegenerateMotionError(
        f"the wand was only translated: its direction hardly changed (its images meet in one point to"
        f" {max(spread_left, spread_right):.4f}); rotate it through many directions while waving"
    )
