"""The wand calibration entry point: labelled markers of each camera's view -> the calibrated cameras.

Paper 002's evolution strategy over the principal points, optionally refined by the bundle
adjustment with the bar length. Views and cameras are lists, camera 0 the reference frame
(its pose the identity); paper 002 calibrates a pair, so two views are what it takes.
"""

from __future__ import annotations

from collections.abc import Sequence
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
    """Each camera's K and lens (k1 k2), and pose: a point X in camera 0's frame is
    ``R[i] @ X + T[i]`` (mm) in camera i's (camera 0: the identity); 1-sigma standard
    deviations (empty for the ES alone), reprojection residuals (px) and the wand score:
    100 x std / mean of the |AC| lengths reconstructed with this calibration."""

    K: list[np.ndarray]
    distortion: list[np.ndarray]
    R: list[np.ndarray]
    T: list[np.ndarray]
    std: dict[str, float]
    residuals_px: np.ndarray
    wand_score: float
    method: str
    frames_used: int
    es_cost: float
    parameter_names: tuple[str, ...] = ()
    covariance: np.ndarray | None = None  # of ``parameter_names`` (bundle adjustment only)
    # Per row of ``residuals_px``: the camera (its index) and the observed pixel.
    residual_camera: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    observed_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    # The bundle adjustment's start: the evolution strategy's own calibration (None for that one).
    evolved: WandCalibration | None = None


def pair_of(views: Sequence[np.ndarray], what: str = "views") -> tuple[np.ndarray, np.ndarray]:
    """The two of ``views``: paper 002's method calibrates a pair."""
    if len(views) != 2:
        raise CalibrationError(f"the wand calibrates a camera pair; got {len(views)} {what}, give two")
    return np.asarray(views[0], float), np.asarray(views[1], float)


def wand_ends_mm(
    K: Sequence[np.ndarray],
    R: Sequence[np.ndarray],
    T: Sequence[np.ndarray],
    views: Sequence[np.ndarray],
    distortion: Sequence[np.ndarray | None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Markers A and C, (F, 3) each in camera 0's frame (mm), triangulated freely (the bar
    length not imposed) from every frame that sees both ends in both views."""
    first, second = pair_of(views)
    lenses = list(distortion) if distortion is not None else [None, None]
    ends = both_ends_seen(first, second)
    # Camera 1's pose relative to camera 0 (camera 0's own is the identity in a calibration).
    R_rel = np.asarray(R[1]) @ np.asarray(R[0]).T
    T_rel = np.asarray(T[1]) - R_rel @ np.asarray(T[0])

    def ideal_pixels(pixels: np.ndarray, camera: int) -> np.ndarray:
        # Triangulation is linear in undistorted pixels: take the lens out first.
        return np.asarray(pixels_from_normalised(K[camera], ideal_coordinates(pixels, K[camera], lenses[camera])))

    A = triangulate(K[0], K[1], R_rel, T_rel, ideal_pixels(first[ends, 0], 0), ideal_pixels(second[ends, 0], 1))
    C = triangulate(K[0], K[1], R_rel, T_rel, ideal_pixels(first[ends, 2], 0), ideal_pixels(second[ends, 2], 1))
    return A, C


def wand_score(
    K: Sequence[np.ndarray],
    R: Sequence[np.ndarray],
    T: Sequence[np.ndarray],
    views: Sequence[np.ndarray],
    distortion: Sequence[np.ndarray | None] | None = None,
) -> float:
    """100 x std / mean of the reconstructed |AC| over frames seeing A and C in both views."""
    A, C = wand_ends_mm(K, R, T, views, distortion)
    lengths = np.linalg.norm(A - C, axis=1)
    return float(100.0 * lengths.std() / lengths.mean())


def calibrate(
    views: Sequence[np.ndarray],
    bar_length_mm: float,
    image_sizes: Sequence[tuple[int, int]],
    method: WandMethod | str = WandMethod.BA,
    with_distortion: bool = False,
    seed: int = 0,
    progress: ProgressCallback = no_progress,
) -> WandCalibration:
    """The cameras from (N, 3, 2) labelled A, B, C pixels in each camera's view (NaN where
    missing); image sizes are (width, height) pixels, one per view. ``method`` "es" is the
    paper (evolution strategy over the principal points), "ba" (default) refines its result
    by bundle adjustment with the bar length."""
    method = parse_method(WandMethod, method)
    left, right = pair_of(views)
    size_left, size_right = pair_of([np.asarray(s) for s in image_sizes], "image sizes")
    image_size_left, image_size_right = (int(size_left[0]), int(size_left[1])), (int(size_right[0]), int(size_right[1]))
    if left.shape != right.shape or left.ndim != 3 or left.shape[1:] != (3, 2):
        raise ValueError(f"the views must all be (N, 3, 2) arrays, got {left.shape} and {right.shape}")
    complete = np.isfinite(left).all(axis=(1, 2)) & np.isfinite(right).all(axis=(1, 2))
    if complete.sum() < 8:
        raise CalibrationError(f"only {int(complete.sum())} frames show all three markers in both cameras; at least 8 are needed")
    check_wand_motion(left, right, image_size_left, image_size_right)
    es = evolve_principal_points(
        left[complete], right[complete], bar_length_mm, image_size_left, image_size_right, EvolutionSettings(seed=seed), progress
    )
    identity = (np.eye(3), np.zeros(3))
    solution = es.solution
    K, R, T = [solution.K_left, solution.K_right], [identity[0], solution.R], [identity[1], solution.T]
    evolved = WandCalibration(
        K,
        [np.zeros(2), np.zeros(2)],
        R,
        T,
        {},
        np.empty((0, 2)),
        wand_score(K, R, T, [left, right]),
        WandMethod.ES.value,
        int(complete.sum()),
        es.cost,
    )
    if method is WandMethod.ES:
        return evolved
    progress("bundle adjustment", 0, 1)
    refined = adjust(left, right, bar_length_mm, es.solution, with_distortion=with_distortion)
    progress("bundle adjustment", 1, 1)
    K, R, T = [refined.K_left, refined.K_right], [identity[0], refined.R], [identity[1], refined.T]
    distortion = [refined.distortion_left, refined.distortion_right]
    return WandCalibration(
        K,
        distortion,
        R,
        T,
        refined.std,
        refined.residuals_px,
        wand_score(K, R, T, [left, right], distortion),
        method.value,
        # the frames the adjustment used: both ends of the wand seen in both views
        int(both_ends_seen(left, right).sum()),
        es.cost,
        refined.parameter_names,
        refined.covariance,
        refined.residual_camera,
        refined.observed_px,
        evolved,
    )
