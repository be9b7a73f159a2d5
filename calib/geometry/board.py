"""A planar checkerboard of known size: its inner corners in an image, and where the camera
was relative to it (``cv2.solvePnP`` with known intrinsics; for views from a camera that
only translated, one rotation shared by every view)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calib.errors import CalibrationError

SUBPIXEL_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


@dataclass(frozen=True)
class Checkerboard:
    """``inner_corners`` (columns, rows) of the pattern, as ``cv2.findChessboardCorners``
    counts them, and the side of one square (mm)."""

    inner_corners: tuple[int, int]
    square_mm: float

    def object_points(self) -> np.ndarray:
        """(columns * rows, 3) the inner corners in the board's frame (mm, z = 0), row-major."""
        columns, rows = self.inner_corners
        grid_x, grid_y = np.meshgrid(np.arange(columns) * self.square_mm, np.arange(rows) * self.square_mm)
        return np.column_stack([grid_x.ravel(), grid_y.ravel(), np.zeros(columns * rows)])


def find_corners(image: np.ndarray, board: Checkerboard) -> np.ndarray:
    """(columns * rows, 2) inner-corner pixels refined to subpixel; CalibrationError when the
    whole board is not found."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if gray.dtype != np.uint8:
        gray = cv2.normalize(gray.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    found, corners = cv2.findChessboardCorners(gray, board.inner_corners, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        raise CalibrationError(f"no {board.inner_corners[0]}x{board.inner_corners[1]} checkerboard (inner corners) in the frame")
    refined = cv2.cornerSubPix(gray, corners, (7, 7), (-1, -1), SUBPIXEL_CRITERIA)
    return refined.reshape(-1, 2).astype(np.float64)


def _oriented(corners_px: np.ndarray) -> np.ndarray:
    """The corners with the first one nearest the image's top-left, so the board's axes do
    not flip from frame to frame (findChessboardCorners may report either end first)."""
    corners = np.asarray(corners_px, float)
    return corners[::-1] if np.linalg.norm(corners[-1]) < np.linalg.norm(corners[0]) else corners


def _coefficients(distortion: np.ndarray) -> np.ndarray:
    coefficients = np.zeros(5)
    coefficients[: len(distortion)] = distortion
    return coefficients


def camera_pose(corners_px: np.ndarray, board: Checkerboard, K: np.ndarray, distortion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation vector, translation): a board point X is R X + t in the camera's frame."""
    ok, rotation_vector, translation = cv2.solvePnP(
        board.object_points(), _oriented(corners_px), K, _coefficients(distortion), flags=cv2.SOLVEPNP_ITERATIVE
    )
    if not ok:
        raise CalibrationError("solvePnP found no pose for the checkerboard")
    return rotation_vector.ravel(), translation.ravel()


def camera_centres_mm(corners_px: Sequence[np.ndarray], board: Checkerboard, K: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """(N, 3) the camera centre in the board's frame (mm) at each of N views taken by a camera
    that only translated: one rotation for all views and a translation each, by least squares
    on every corner's reprojection. A view alone confuses a sideways shift with a tilt (the
    board's perspective barely tells them apart: 0.1-0.3 mm at 500 mm measured on rendered
    views); the shared rotation removes that."""
    views = [_oriented(c) for c in corners_px]
    poses = [camera_pose(c, board, K, distortion) for c in views]
    start_rotation = Rotation.from_rotvec([r for r, _ in poses]).mean().as_rotvec()
    object_points = board.object_points()
    coefficients = _coefficients(distortion)
    observed = np.concatenate(views).ravel()

    def residuals(x: np.ndarray) -> np.ndarray:
        projected = [
            cv2.projectPoints(object_points, x[:3], x[3 + 3 * i : 6 + 3 * i], K, coefficients)[0].reshape(-1, 2) for i in range(len(views))
        ]
        return np.concatenate(projected).ravel() - observed

    x0 = np.concatenate([start_rotation, *[t for _, t in poses]])
    solution = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    R = Rotation.from_rotvec(solution.x[:3]).as_matrix()
    translations = solution.x[3:].reshape(-1, 3)
    return -translations @ R  # C = -R^T t for each view
