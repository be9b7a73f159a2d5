"""Linear self-calibration of all five intrinsics from orthogonal stage translations.

Paper 000 (Wu, Li, Hu). For a pure translation t of the scene points in camera coordinates
(X' = X + t) viewing the plane n^T X = d, the homography from base-frame pixels to
moved-frame pixels is H = sigma (I + K t n^T K^-1 / d) (equation (3)). H - sigma I = e a^T is
rank one, with e ~ K t the focus of expansion (the vanishing point of t) and a ~ K^-T n. Two
orthogonal translations give e1^T w e2 = 0 with w = K^-T K^-1; equation (10),
(H1 - s1 I)^T w (H2 - s2 I) = (e1^T w e2) a1 a2^T, carries exactly this one scalar.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from calib.camera import Intrinsics
from calib.errors import NotPositiveDefiniteError
from calib.geometry.normalization import normalizing_transform
from calib.selfcal.observability import (
    REQUIRED_RANK,
    Observability,
    describe_degeneracy,
    figure_and_rank,
    group_pair_indices,
    pair_constraint_rows,
    raise_if_degenerate,
    symmetric_from_coordinates,
)

# s1 / s5 of the stacked system above which the solve is refused. Measured: well-spread
# designs sit at 3-8, marginal ones about 30, degenerate ones at 350 and beyond.
DEFAULT_MAX_CONDITION = 100.0

# The 2x2 minors of H - sigma I that are linear in sigma: the six non-principal ones.
_PAIRS = ((0, 1), (0, 2), (1, 2))
_MINORS = [(rows, columns) for rows in _PAIRS for columns in _PAIRS if rows != columns]
_ROWS_I = np.array([r[0] for r, _ in _MINORS])
_ROWS_J = np.array([r[1] for r, _ in _MINORS])
_COLS_K = np.array([c[0] for _, c in _MINORS])
_COLS_L = np.array([c[1] for _, c in _MINORS])


def translation_homography(K: np.ndarray, t: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    """Equation (3) with sigma = 1: H = I + K t n^T K^-1 / d, base pixels -> moved pixels.

    ``t`` (3,) moves the scene points in camera coordinates (X' = X + t), ``n`` (3,) is the
    unit normal and ``d`` the distance of the plane n^T X = d in the base camera frame.
    """
    return np.eye(3) + K @ np.outer(t, n) @ np.linalg.inv(K) / d


def sigma_from_minors(H: np.ndarray) -> np.ndarray:
    """The scale sigma of a translation homography, paper 000 section 2.3, equation (7).

    H - sigma I is rank one, so all nine 2x2 minors vanish; six of them are linear in sigma
    (a sigma + b = 0) and sigma is their least-squares solution -sum(ab) / sum(a^2). The
    solver uses this form: the eigenvalue form (``sigma_from_eigenvalues``) agrees on exact
    data but, measured on noisy homographies, biases fu by about +20 px at 1 px noise and is
    5x less accurate, because noise splits the double eigenvalue into a complex pair.

    ``H`` is (3, 3) or a stack (..., 3, 3); returns a scalar array of the batch shape.
    """
    H = np.asarray(H, dtype=float)
    h_ik = H[..., _ROWS_I, _COLS_K]
    h_jl = H[..., _ROWS_J, _COLS_L]
    h_il = H[..., _ROWS_I, _COLS_L]
    h_jk = H[..., _ROWS_J, _COLS_K]
    d_ik = (_ROWS_I == _COLS_K).astype(float)
    d_jl = (_ROWS_J == _COLS_L).astype(float)
    d_il = (_ROWS_I == _COLS_L).astype(float)
    d_jk = (_ROWS_J == _COLS_K).astype(float)
    # (h_ik - s d_ik)(h_jl - s d_jl) - (h_il - s d_il)(h_jk - s d_jk) = a s + b; the s^2 terms
    # cancel because no non-principal minor has two diagonal entries.
    a = -(d_ik * h_jl + d_jl * h_ik) + (d_il * h_jk + d_jk * h_il)
    b = h_ik * h_jl - h_il * h_jk
    return -np.sum(a * b, axis=-1) / np.sum(a * a, axis=-1)


def sigma_from_eigenvalues(H: np.ndarray) -> np.ndarray:
    """sigma as the median real part of the eigenvalues of H (batched like the minors form).

    H = sigma (I + u v^T) has eigenvalues sigma, sigma, sigma (1 + v^T u); the median is the
    double one. Kept for comparison; see ``sigma_from_minors`` for why it is not used.
    """
    eigenvalues = np.linalg.eigvals(np.asarray(H, dtype=float))
    return np.median(eigenvalues.real, axis=-1)


def focus_of_expansion(H: np.ndarray, sigma: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rank-one factors of H / sigma - I = e a^T for (3, 3) or (..., 3, 3) H.

    ``e`` (the column direction, unit length) is the focus of expansion ~ K t; ``a`` (the row
    direction, carrying the magnitude) is the plane's vanishing line ~ K^-T n / d. The best
    rank-one approximation is used, so noisy H is fine. The sign of the pair is arbitrary.
    """
    H = np.asarray(H, dtype=float)
    if sigma is None:
        sigma = sigma_from_minors(H)
    rank_one = H / np.asarray(sigma)[..., None, None] - np.eye(3)
    u, s, vt = np.linalg.svd(rank_one)
    return u[..., :, 0], s[..., 0:1] * vt[..., 0, :]


_SIGMA_METHODS = {"minors": sigma_from_minors, "eigenvalues": sigma_from_eigenvalues}


@dataclass(frozen=True)
class LinearSolution(Intrinsics):
    """The linear estimate with what the solve saw.

    ``singular_values`` (6,) are those of the stacked system in normalised coordinates;
    ``condition_number`` is s1 / s5; ``foe`` is (n_translations, 3), the unit focus of
    expansion of each translation in normalised coordinates, in input order;
    ``sigma`` the scale of each input homography.
    """

    singular_values: np.ndarray
    condition_number: float
    pair_count: int
    foe: np.ndarray
    sigma: np.ndarray


def _as_groups(groups: Sequence[Sequence[np.ndarray]]) -> list[np.ndarray]:
    stacked = [np.asarray(g, dtype=float) for g in groups]
    for number, g in enumerate(stacked, start=1):
        if g.ndim != 3 or g.shape[1:] != (3, 3) or g.shape[0] not in (2, 3):
            raise ValueError(f"group {number} must hold 2 or 3 homographies of shape (3, 3), got shape {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"group {number} has a homography with NaN or infinite entries")
    return stacked


def upper_triangular_root(C: np.ndarray) -> np.ndarray:
    """K with K K^T = C^-1, upper triangular, positive diagonal, K[2, 2] = 1.

    The algorithm of paper 000 section 4, steps 6.1-6.4: invert, Cholesky C^-1 = V V^T, RQ
    V = K Q, fix the signs of the diagonal, normalise. Raises NotPositiveDefiniteError when
    C is not positive definite.
    """
    try:
        V = np.linalg.cholesky(np.linalg.inv(C))
    except np.linalg.LinAlgError as error:
        raise NotPositiveDefiniteError(
            "the estimated image of the absolute conic is not positive definite (too much noise"
            " for this motion set): add groups or reduce the feature-position noise"
        ) from error
    R, _ = scipy.linalg.rq(V)
    R = R * np.sign(np.diag(R))[None, :]
    return R / R[2, 2]


def linear_intrinsics(
    groups: Sequence[Sequence[np.ndarray]],
    image_size: tuple[float, float] | None = None,
    image_center: tuple[float, float] | None = None,
    max_condition: float = DEFAULT_MAX_CONDITION,
    sigma_method: str = "minors",
) -> LinearSolution:
    """K from groups of homographies of mutually orthogonal translations, paper 000 sec. 4.

    ``groups``: a sequence of groups, each a sequence of 2 or 3 (3, 3) homographies mapping
    the group's base-frame pixels to its moved-frame pixels, for translations that are
    mutually orthogonal (one pair per group of two, three pairs per group of three, the
    paper's 3.2.1). Different groups may view different planes. ``image_size`` (width,
    height) turns on the normalisation of ``calib.geometry.normalization``, which the SVD needs to be
    accurate; ``image_center`` overrides the centre it uses (e.g. (0, 0) for coordinates
    already centred). ``sigma_method`` "eigenvalues" swaps in ``sigma_from_eigenvalues``
    (for comparison only: see ``sigma_from_minors``).

    Steps: sigma from the minors (eq. (7)); the rank-one factor e of H / sigma - I; one row
    e1^T w e2 = 0 per orthogonal pair (eq. (10), (14)); the least-squares null vector of the
    stack (eq. (16), step 5); then ``upper_triangular_root``.

    Raises DegenerateMotionError for fewer than five pairs or a system whose s1 / s5 exceeds
    ``max_condition`` (the message names the cause found in the FOE directions), and
    NotPositiveDefiniteError when the solution is not the image of a real camera.
    """
    stacked = _as_groups(groups)
    sizes = [len(g) for g in stacked]
    index = group_pair_indices(sizes)
    N = np.eye(3) if image_size is None else normalizing_transform(image_size, image_center)
    H = np.concatenate(stacked) if stacked else np.empty((0, 3, 3))
    H_normalised = N @ H @ np.linalg.inv(N)
    if sigma_method not in _SIGMA_METHODS:
        raise ValueError(f"sigma_method must be one of {sorted(_SIGMA_METHODS)}, got {sigma_method!r}")
    sigma = _SIGMA_METHODS[sigma_method](H_normalised)
    foe, _ = focus_of_expansion(H_normalised, sigma)
    offsets = np.cumsum([0, *sizes])
    first = np.array([foe[offsets[g] + i] for g, i, _ in index]).reshape(-1, 3)
    second = np.array([foe[offsets[g] + j] for g, _, j in index]).reshape(-1, 3)
    rows = pair_constraint_rows(first, second)
    _, singular_values, vt = np.linalg.svd(rows)
    figure, rank = figure_and_rank(singular_values, 1.0 / max_condition)
    if len(index) < REQUIRED_RANK or figure < 1.0 / max_condition:
        by_group = [foe[offsets[g] : offsets[g + 1]] for g in range(len(sizes))]
        causes = describe_degeneracy(by_group) if by_group else []
        raise_if_degenerate(Observability(figure, rank, singular_values, len(index), causes), 1.0 / max_condition)
    C = symmetric_from_coordinates(vt[-1])
    if np.trace(C) < 0:
        C = -C
    K_normalised = upper_triangular_root(C)
    K = np.linalg.inv(N) @ K_normalised
    K = K / K[2, 2]
    return LinearSolution(
        K=K,
        singular_values=singular_values,
        condition_number=float(singular_values[0] / singular_values[REQUIRED_RANK - 1]),
        pair_count=len(index),
        foe=foe,
        sigma=sigma,
    )
