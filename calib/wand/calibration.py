"""The wand calibration entry point: labelled markers of both cameras -> the calibrated pair.

Paper 002's evolution strategy over the principal points, optionally refined by the bundle
adjustment with the bar length.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.camera import ideal_coordinates, pixels_from_normalised
from calib.errors import CalibrationError
from calib.geometry.two_view import triangulate
from calib.methods import WandMethod, parse_method
from calib.progress import ProgressCallback, no_progress
from calib.wand.adjust import adjust, both_ends_seen
from calib.wand.evolution import EvolutionSettings, evolve_principal_points
from calib.wand.motion import check_wand_motion


@dataclass(frozen=True)
class WandCalibration:
    """Both cameras, the right camera's pose (X_right = R X_left + T, mm), 1-sigma
    standard deviations (empty for the ES alone), reprojection residuals (px) and the
    wand score: 100 x std / mean of the |AC| lengths reconstructed with this calibration."""

    K_left: np.ndarray
    K_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    distortion_left: np.ndarray
    distortion_right: np.ndarray
    std: dict[str, float]
    residuals_px: np.ndarray
    wand_score: float
    method: str
    frames_used: int
    es_cost: float
    parameter_names: tuple[str, ...] = ()
    covariance: np.ndarray | None = None  # of ``parameter_names`` (bundle adjustment only)
    # Per row of ``residuals_px``: the camera (0 left, 1 right) and the observed pixel.
    residual_camera: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    observed_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))


def wand_ends_mm(
    K_left: np.ndarray,
    K_right: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    distortion_left: np.ndarray | None = None,
    distortion_right: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Markers A and C, (F, 3) each in the left camera's frame (mm), triangulated freely (the
    bar length not imposed) from every frame that sees both ends in both views."""
    ends = both_ends_seen(left, right)

    def ideal_pixels(pixels: np.ndarray, K: np.ndarray, distortion: np.ndarray | None) -> np.ndarray:
        # Triangulation is linear in undistorted pixels: take the lens out first.
        return np.asarray(pixels_from_normalised(K, ideal_coordinates(pixels, K, distortion)))

    A = triangulate(
        K_left, K_right, R, T, ideal_pixels(left[ends, 0], K_left, distortion_left), ideal_pixels(right[ends, 0], K_right, distortion_right)
    )
    C = triangulate(
        K_left, K_right, R, T, ideal_pixels(left[ends, 2], K_left, distortion_left), ideal_pixels(right[ends, 2], K_right, distortion_right)
    )
    return A, C


def wand_score(
    K_left: np.ndarray,
    K_right: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    distortion_left: np.ndarray | None = None,
    distortion_right: np.ndarray | None = None,
) -> float:
    """100 x std / mean of the reconstructed |AC| over frames seeing A and C in both views."""
    A, C = wand_ends_mm(K_left, K_right, R, T, left, right, distortion_left, distortion_right)
    lengths = np.linalg.norm(A - C, axis=1)
    return float(100.0 * lengths.std() / lengths.mean())


def calibrate(
    left: np.ndarray,
    right: np.ndarray,
    bar_length_mm: float,
    image_size_left: tuple[int, int],
    image_size_right: tuple[int, int],
    method: WandMethod | str = WandMethod.BA,
    with_distortion: bool = False,
    seed: int = 0,
    progress: ProgressCallback = no_progress,
) -> WandCalibration:
    """Stereo calibration from (N, 3, 2) labelled A, B, C pixels per camera (NaN where
    missing); image sizes are (width, height) pixels. ``method`` "es" is the paper
    (evolution strategy over the principal points), "ba" (default) refines its result by
    bundle adjustment with the bar length."""
    method = parse_method(WandMethod, method)
    left, right = np.asarray(left, float), np.asarray(right, float)
    if left.shape != right.shape or left.ndim != 3 or left.shape[1:] != (3, 2):
        raise ValueError(f"left and right must both be (N, 3, 2) arrays, got {left.shape} and {right.shape}")
    complete = np.isfinite(left).all(axis=(1, 2)) & np.isfinite(right).all(axis=(1, 2))
    if complete.sum() < 8:
        raise CalibrationError(f"only {int(complete.sum())} frames show all three markers in both cameras; at least 8 are needed")
    check_wand_motion(left, right, image_size_left, image_size_right)
    es = evolve_principal_points(
        left[complete], right[complete], bar_length_mm, image_size_left, image_size_right, EvolutionSettings(seed=seed), progress
    )
    if method is WandMethod.ES:
        solution = es.solution
        return WandCalibration(
            solution.K_left,
            solution.K_right,
            solution.R,
            solution.T,
            np.zeros(2),
            np.zeros(2),
            {},
            np.empty((0, 2)),
            wand_score(solution.K_left, solution.K_right, solution.R, solution.T, left, right),
            method.value,
            int(complete.sum()),
            es.cost,
        )
    progress("bundle adjustment", 0, 1)
    refined = adjust(left, right, bar_length_mm, es.solution, with_distortion=with_distortion)
    progress("bundle adjustment", 1, 1)
    return WandCalibration(
        refined.K_left,
        refined.K_right,
        refined.R,
        refined.T,
        refined.distortion_left,
        refined.distortion_right,
        refined.std,
        refined.residuals_px,
        wand_score(refined.K_left, refined.K_right, refined.R, refined.T, left, right, refined.distortion_left, refined.distortion_right),
        method.value,
        # the frames the adjustment used: both ends of the wand seen in both views
        int(both_ends_seen(left, right).sum()),
        es.cost,
        refined.parameter_names,
        refined.covariance,
        refined.residual_camera,
        refined.observed_px,
    )
