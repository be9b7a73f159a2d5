"""Paper 002's closed-form chain for a candidate pair of principal points (Zhang, Chen, Ye, Che).

The focal length from the semi-calibrated fundamental matrix (equations (7)-(10), Sturm's
equal-focal case), E, R, T with cheirality (equation (11)), the metric scale from the bar
length (equations (12)-(14)) and the cost of equation (17). The two-view steps themselves
(F, E -> R, T, triangulation) are ``calib.geometry.two_view``. Conventions: left and right
are (N, 2) pixel arrays; a point X in the left camera's frame is ``R @ X + T`` in the right
camera's frame (the paper writes [R | -R T_paper], so T = -R T_paper); F satisfies
m_r^T F m_l = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import SingularConfigurationError
from calib.geometry.two_view import fundamental_matrix, pose_from_essential, skew_matrix, triangulate

Point2 = tuple[float, float] | np.ndarray  # a pixel position (u, v)
ALPHA, BETA = 1.0, 0.05  # equation (17): bar-length error weighted over the epipolar term


def _centring(principal_point: np.ndarray) -> np.ndarray:
    return np.array([[1.0, 0.0, principal_point[0]], [0.0, 1.0, principal_point[1]], [0.0, 0.0, 1.0]])


def semi_calibrated(F: np.ndarray, principal_left: Point2, principal_right: Point2) -> np.ndarray:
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
    not_determined = SingularConfigurationError(
        "the focal length is not determined by the fundamental matrix for this rig (Sturm's singular case: the optical"
        " axes meet at a point equidistant from both cameras, or are parallel); tilt or move one camera"
    )
    if max(abs(quartic), abs(quadratic), abs(constant)) < singular_tol:
        raise not_determined
    roots = [r.real for r in np.roots([quartic, quadratic, constant]) if abs(r.imag) <= 1e-9 * max(abs(r), 1.0) and r.real > singular_tol]
    if not roots:
        raise not_determined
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
    left: np.ndarray,
    right: np.ndarray,
    principal_left: Point2,
    principal_right: Point2,
    bar_length_mm: float,
    F: np.ndarray | None = None,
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
    essential = skew_matrix(T) @ R  # X_r = R X_l + T  =>  x_r^T [T]x R x_l = 0
    rays_left = np.column_stack([flat_left, np.ones(len(flat_left))]) @ np.linalg.inv(K_left).T
    rays_right = np.column_stack([flat_right, np.ones(len(flat_right))]) @ np.linalg.inv(K_right).T
    epipolar = np.abs(np.sum(rays_right * (rays_left @ essential.T), axis=1))
    cost = ALPHA * float(np.mean(np.abs(lengths - bar_length_mm))) + BETA * float(np.mean(epipolar))
    return WandSolution(K_left, K_right, R, scale * T, scale, lengths, cost)
