"""A planar checkerboard of known size: its inner corners in an image, and where the camera
was relative to it (for views from a camera that only translated, one rotation shared by
every view).

The pose is solved through the calibration's own camera model (``calib.camera``): corners
are taken to ideal normalised coordinates by the full K^-1, skew included, and the lens,
and the reprojection is ``calib.camera.project``. OpenCV's pose solvers and projection
ignore K[0, 1]: with a skew of 0.2 px they measured a stage's 0.1 degree squareness as
0.1126 +- 0.0014 degrees, 9 sigma off."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calib.camera import ideal_coordinates, project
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


def camera_pose(corners_px: np.ndarray, board: Checkerboard, K: np.ndarray, distortion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation vector, translation): a board point X is R X + t in the camera's frame."""
    # solvePnP is given the corners' ideal normalised coordinates and an identity camera, so
    # that K's skew and the lens are applied as the calibration applies them, not as OpenCV does.
    ideal = ideal_coordinates(_oriented(corners_px), K, distortion if np.any(distortion) else None)
    ok, rotation_vector, translation = cv2.solvePnP(board.object_points(), ideal, np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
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
    lens = distortion if np.any(distortion) else None
    observed = np.concatenate(views).ravel()

    def residuals(x: np.ndarray) -> np.ndarray:
        rotation = cv2.Rodrigues(x[:3])[0]
        projected = [project(K, object_points @ rotation.T + x[3 + 3 * i : 6 + 3 * i], lens) for i in range(len(views))]
        return np.concatenate(projected).ravel() - observed

    x0 = np.concatenate([start_rotation, *[t for _, t in poses]])
    solution = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    R = Rotation.from_rotvec(solution.x[:3]).as_matrix()
    translations = solution.x[3:].reshape(-1, 3)
    return -translations @ R  # C = -R^T t for each view
