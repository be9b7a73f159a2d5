"""Two-camera calibration from a moving three-marker wand, paper 002 (Zhang, Chen, Ye, Che).

This module holds the paper's closed-form chain for a candidate pair of principal points:
the normalised 8-point fundamental matrix (its ref. [31], OpenCV's FM_8POINT), the focal
length from the semi-calibrated fundamental matrix (equations (7)-(10), Sturm's equal-focal
case), E, R, T with cheirality (equation (11)), the metric scale from the bar length
(equations (12)-(14)) and the cost of equation (17). Conventions: left and right are
(N, 2) pixel arrays; a point X in the left camera's frame is ``R @ X + T`` in the right
camera's frame (the paper writes [R | -R T_paper], so T = -R T_paper); F satisfies
m_r^T F m_l = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calib.errors import CalibrationError, DegenerateMotionError

ALPHA, BETA = 1.0, 0.05  # equation (17): bar-length error weighted over the epipolar term


class SingularConfigurationError(CalibrationError):
    """The rig makes the equal-focal solution from F undefined (Sturm's singular case: the
    optical axes meet at a point equidistant from both cameras, or are parallel)."""


def fundamental_matrix(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Normalised 8-point F with m_r^T F m_l = 0, from (N >= 8, 2) correspondences."""
    left = np.ascontiguousarray(left, np.float64).reshape(-1, 2)
    right = np.ascontiguousarray(right, np.float64).reshape(-1, 2)
    if len(left) < 8:
        raise CalibrationError(f"the fundamental matrix needs at least 8 correspondences, got {len(left)}")
    F, _ = cv2.findFundamentalMat(left, right, cv2.FM_8POINT)
    if F is None or F.shape != (3, 3):
        raise CalibrationError("the correspondences do not determine a fundamental matrix (degenerate wand motion?)")
    return F / np.linalg.norm(F)


def _centring(principal_point: np.ndarray) -> np.ndarray:
    return np.array([[1.0, 0.0, principal_point[0]], [0.0, 1.0, principal_point[1]], [0.0, 0.0, 1.0]])


def semi_calibrated(F: np.ndarray, principal_left, principal_right) -> np.ndarray:
    """Equation (7) with unit aspect ratio: G = A_r^T F A_l, with A the shift to a principal
    point; G ~ diag(1, 1, f) E diag(1, 1, f) when both cameras have focal length f."""
    return _centring(np.asarray(principal_right, float)).T @ F @ _centring(np.asarray(principal_left, float))


def focal_from_semi_calibrated(G: np.ndarray, nominal_focal_px: float = 1000.0, singular_tol: float = 1e-6) -> float:
    """The common focal length (pixels) from G, equations (8)-(10).

    G is first rebalanced as if pixels were measured in units of ``nominal_focal_px``
    (diag(1, 1, 1/s) G diag(1, 1, 1/s) has focal length f / s), so that the SVD's third-row
    terms are of order one and the tolerance below means the same for every camera. The
    quadratic (8) in f^2 has two roots; the linear equations (9) and (10) each give f^2 on
    their own and pick the root nearest to them (the spurious one is far). Raises
    SingularConfigurationError when (9) and (10) vanish: Sturm's singular case.
    """
    balance = np.diag([1.0, 1.0, 1.0 / nominal_focal_px])
    U, singular, Vt = np.linalg.svd(balance @ G @ balance / np.linalg.norm(balance @ G @ balance))
    a, b = singular[0], singular[1]
    u1, u2, v1, v2 = U[2, 0], U[2, 1], Vt[0, 2], Vt[1, 2]
    quartic = a * a * (1 - u1**2) * (1 - v1**2) - b * b * (1 - u2**2) * (1 - v2**2)
    quadratic = a * a * (u1**2 + v1**2 - 2 * u1**2 * v1**2) - b * b * (u2**2 + v2**2 - 2 * u2**2 * v2**2)
    constant = a * a * u1**2 * v1**2 - b * b * u2**2 * v2**2
    common = a * u1 * v1 + b * u2 * v2
    linear = [
        (a * u1 * u2 * (1 - v1**2) + b * v1 * v2 * (1 - u2**2), u2 * v1 * common),
        (a * v1 * v2 * (1 - u1**2) + b * u1 * u2 * (1 - v2**2), u1 * v2 * common),
    ]
    estimates = [-c / k for k, c in linear if abs(k) > singular_tol and -c / k > 0]
    singular = SingularConfigurationError(
        "the focal length is not determined by the fundamental matrix for this rig (Sturm's singular case: the optical"
        " axes meet at a point equidistant from both cameras, or are parallel); tilt or move one camera"
    )
    if max(abs(quartic), abs(quadratic), abs(constant)) < singular_tol:
        raise singular
    roots = [r.real for r in np.roots([quartic, quadratic, constant]) if abs(r.imag) <= 1e-9 * max(abs(r), 1.0) and r.real > singular_tol]
    if not roots:
        raise singular
    if estimates:
        reference = float(np.mean(estimates))
        best = min(roots, key=lambda r: abs(r - reference))
    elif len(roots) == 1:
        # Coplanar optical axes make (9) and (10) vanish; the quadratic alone still decides.
        best = roots[0]
    else:
        raise SingularConfigurationError(
            f"two focal lengths ({', '.join(f'{np.sqrt(r) * nominal_focal_px:.1f}' for r in roots)} px) fit the fundamental"
            " matrix equally and (9)-(10) cannot choose (coplanar optical axes); tilt one camera out of the common plane"
        )
    return float(np.sqrt(best)) * nominal_focal_px


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def triangulate(K_left, K_right, R, T, left, right) -> np.ndarray:
    """(N, 3) points in the left camera's frame from (N, 2) pixels (linear, cv2)."""
    P_left = K_left @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P_right = K_right @ np.hstack([R, np.asarray(T, float).reshape(3, 1)])
    homogeneous = cv2.triangulatePoints(P_left, P_right, np.asarray(left, float).T, np.asarray(right, float).T)
    return (homogeneous[:3] / homogeneous[3]).T


def pose_from_essential(E: np.ndarray, K_left, K_right, left, right) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) with |T| = 1 from E by SVD (equation (11)): of the four candidates, the one
    that puts the most triangulated points in front of both cameras (cheirality)."""
    U, _, Vt = np.linalg.svd(E)
    if np.linalg.det(U) < 0:
        U = -U
    if np.linalg.det(Vt) < 0:
        Vt = -Vt
    Z = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    best, best_count = None, -1
    # A spread sample of points decides the sign ambiguity as well as all of them would.
    sample = np.linspace(0, len(left) - 1, min(len(left), 24)).astype(int)
    left, right = np.asarray(left)[sample], np.asarray(right)[sample]
    for R in (U @ Z @ Vt, U @ Z.T @ Vt):
        for T in (U[:, 2], -U[:, 2]):
            points = triangulate(K_left, K_right, R, T, left, right)
            in_front = np.sum((points[:, 2] > 0) & ((points @ R.T + T)[:, 2] > 0))
            if in_front > best_count:
                best, best_count = (R, T), in_front
    return best


@dataclass(frozen=True)
class WandSolution:
    """The closed-form chain for one pair of principal points."""

    K_left: np.ndarray
    K_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    scale: float
    bar_lengths_mm: np.ndarray
    cost: float


def solve_for_principal_points(
    left: np.ndarray, right: np.ndarray, principal_left, principal_right, bar_length_mm: float, F: np.ndarray | None = None,
) -> WandSolution:
    """Equations (7)-(17) for a candidate principal-point pair.

    ``left``, ``right`` are (N, 3, 2) labelled A, B, C pixels of frames seen by both cameras
    (no NaN). The focal length is common to both cameras (the paper's assumption).
    """
    left = np.asarray(left, float)
    right = np.asarray(right, float)
    flat_left, flat_right = left.reshape(-1, 2), right.reshape(-1, 2)
    if F is None:
        F = fundamental_matrix(flat_left, flat_right)
    f = focal_from_semi_calibrated(semi_calibrated(F, principal_left, principal_right))
    K_left = np.array([[f, 0.0, principal_left[0]], [0.0, f, principal_left[1]], [0.0, 0.0, 1.0]])
    K_right = np.array([[f, 0.0, principal_right[0]], [0.0, f, principal_right[1]], [0.0, 0.0, 1.0]])
    E = K_right.T @ F @ K_left
    R, T = pose_from_essential(E, K_left, K_right, flat_left, flat_right)
    points = triangulate(K_left, K_right, R, T, flat_left, flat_right).reshape(-1, 3, 3)
    unit_lengths = np.linalg.norm(points[:, 0] - points[:, 2], axis=1)
    scale = bar_length_mm * float(np.mean(1.0 / unit_lengths))  # equation (14)
    lengths = scale * unit_lengths
    # Equation (16): the coplanarity residual of each marker, in normalised coordinates so
    # that it does not depend on the pixel scale.
    essential = _skew(T) @ R  # X_r = R X_l + T  =>  x_r^T [T]x R x_l = 0
    rays_left = np.column_stack([flat_left, np.ones(len(flat_left))]) @ np.linalg.inv(K_left).T
    rays_right = np.column_stack([flat_right, np.ones(len(flat_right))]) @ np.linalg.inv(K_right).T
    epipolar = np.abs(np.sum(rays_right * (rays_left @ essential.T), axis=1))
    cost = ALPHA * float(np.mean(np.abs(lengths - bar_length_mm))) + BETA * float(np.mean(epipolar))
    return WandSolution(K_left, K_right, R, scale * T, scale, lengths, cost)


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


def wand_score(K_left, K_right, R, T, left, right) -> float:
    """100 x std / mean of the reconstructed |AC| over frames seeing A and C in both views."""
    ends = np.isfinite(left[:, [0, 2]]).all(axis=(1, 2)) & np.isfinite(right[:, [0, 2]]).all(axis=(1, 2))
    A = triangulate(K_left, K_right, R, T, left[ends, 0], right[ends, 0])
    C = triangulate(K_left, K_right, R, T, left[ends, 2], right[ends, 2])
    lengths = np.linalg.norm(A - C, axis=1)
    return float(100.0 * lengths.std() / lengths.mean())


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
    return float(singular[-1] / singular[0]), np.array([point[0] / scale + centre[0] * point[2], point[1] / scale + centre[1] * point[2], point[2]])


def check_wand_motion(left: np.ndarray, right: np.ndarray, image_size_left, image_size_right, tol: float = 0.02) -> None:
    """Raise DegenerateMotionError for the wand motions that cannot calibrate: a wand whose
    direction never changes (only translated), and the special case of a wand kept
    parallel to the baseline (its images then all pass through the epipoles)."""
    complete = np.isfinite(left).all(axis=(1, 2)) & np.isfinite(right).all(axis=(1, 2))
    left, right = left[complete], right[complete]
    spread_left, point_left = _common_point(left[:, 0], left[:, 2], image_size_left)
    spread_right, point_right = _common_point(right[:, 0], right[:, 2], image_size_right)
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


def calibrate(
    left: np.ndarray, right: np.ndarray, bar_length_mm: float, method: str = "ba",
    image_size_left: tuple[int, int] = (512, 512), image_size_right: tuple[int, int] = (512, 512),
    with_distortion: bool = False, seed: int = 0,
) -> WandCalibration:
    """Stereo calibration from (N, 3, 2) labelled A, B, C pixels per camera (NaN where
    missing). ``method`` "es" is the paper (evolution strategy over the principal points),
    "ba" (default) refines its result by bundle adjustment with the bar length."""
    from calib.wand_ba import adjust
    from calib.wand_es import EvolutionSettings, evolve_principal_points

    if method not in ("es", "ba"):
        raise ValueError(f"method must be 'es' or 'ba', got {method!r}")
    left, right = np.asarray(left, float), np.asarray(right, float)
    if left.shape != right.shape or left.ndim != 3 or left.shape[1:] != (3, 2):
        raise ValueError(f"left and right must both be (N, 3, 2) arrays, got {left.shape} and {right.shape}")
    complete = np.isfinite(left).all(axis=(1, 2)) & np.isfinite(right).all(axis=(1, 2))
    if complete.sum() < 8:
        raise CalibrationError(f"only {int(complete.sum())} frames show all three markers in both cameras; at least 8 are needed")
    check_wand_motion(left, right, image_size_left, image_size_right)
    es = evolve_principal_points(left[complete], right[complete], bar_length_mm, image_size_left, image_size_right,
                                 EvolutionSettings(seed=seed))
    if method == "es":
        solution = es.solution
        return WandCalibration(solution.K_left, solution.K_right, solution.R, solution.T, np.zeros(2), np.zeros(2), {},
                               np.empty((0, 2)), wand_score(solution.K_left, solution.K_right, solution.R, solution.T, left, right),
                               "es", int(complete.sum()), es.cost)
    refined = adjust(left, right, bar_length_mm, es.solution, with_distortion=with_distortion)
    return WandCalibration(refined.K_left, refined.K_right, refined.R, refined.T, refined.distortion_left, refined.distortion_right,
                           refined.std, refined.residuals_px, wand_score(refined.K_left, refined.K_right, refined.R, refined.T, left, right),
                           "ba", int(len(left)), es.cost)
