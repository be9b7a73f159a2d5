"""Whether a set of orthogonal translation groups fixes all five intrinsics.

Paper 000, Proposition 2: the groups determine w = K^-T K^-1 up to scale exactly when the
rows sym(t1 t2^T) of all orthogonal pairs, stacked, have rank 5 (the identity, i.e. the
camera at the truth, is always in their null space). This module computes that from the
stage directions alone, so a planner can judge a motion set before anything moves, and it
explains a rank-deficient set in words. The same rows, built from focus-of-expansion
vectors instead of stage directions, are the linear system of ``calib.selfcal.linear``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from calib.errors import DegenerateMotionError

REQUIRED_RANK = 5
# Normalised 5th singular value below which a motion set is refused: measured, random
# 8-group designs have a median of 0.28 (5th percentile 0.14); moves within 5 degrees of one
# plane give about 0.002; five random groups scatter from 0.008 to 0.26.
DEFAULT_MIN_FIGURE = 0.05
_SQRT2 = np.sqrt(2.0)


def pair_constraint_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows r with r . c = a^T C b for symmetric C, for (n, 3) direction pairs a, b.

    c holds C in an orthonormal basis of symmetric matrices,
    (C11, C22, C33, sqrt2 C12, sqrt2 C13, sqrt2 C23), so singular values do not depend on
    how the coordinate axes are rotated. Returns (n, 6).
    """
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    return np.column_stack(
        [
            a[:, 0] * b[:, 0],
            a[:, 1] * b[:, 1],
            a[:, 2] * b[:, 2],
            (a[:, 0] * b[:, 1] + a[:, 1] * b[:, 0]) / _SQRT2,
            (a[:, 0] * b[:, 2] + a[:, 2] * b[:, 0]) / _SQRT2,
            (a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1]) / _SQRT2,
        ]
    )


def symmetric_from_coordinates(c: np.ndarray) -> np.ndarray:
    """Inverse of the basis of ``pair_constraint_rows``: (6,) -> symmetric (3, 3)."""
    c11, c22, c33, c12, c13, c23 = c[0], c[1], c[2], c[3] / _SQRT2, c[4] / _SQRT2, c[5] / _SQRT2
    return np.array([[c11, c12, c13], [c12, c22, c23], [c13, c23, c33]])


def group_pair_indices(group_sizes: Sequence[int]) -> list[tuple[int, int, int]]:
    """(group, first, second) for every orthogonal pair: a group of two gives one pair,
    a group of three mutually orthogonal translations gives three (paper 000, 3.2.1)."""
    pairs: list[tuple[int, int, int]] = []
    for group, size in enumerate(group_sizes):
        if size not in (2, 3):
            raise ValueError(f"group {group + 1} has {size} translations; a group has 2 or 3")
        pairs.extend((group, i, j) for i, j in combinations(range(size), 2))
    return pairs


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def _plane_deviation_deg(directions: np.ndarray) -> float:
    """Largest angle (degrees) between any of the (k, 3) unit directions and their best plane."""
    normal = np.linalg.svd(directions)[2][-1]
    return float(np.degrees(np.arcsin(np.clip(np.max(np.abs(directions @ normal)), 0.0, 1.0))))


def _parallel(a: np.ndarray, b: np.ndarray, tol_deg: float) -> bool:
    return abs(float(a @ b)) >= np.cos(np.radians(tol_deg))


def describe_degeneracy(groups: Sequence[np.ndarray], tol_deg: float = 2.0) -> list[str]:
    """Plain-language causes of a poorly constrained motion set, most global first.

    ``groups`` are (k, 3) direction arrays (stage directions, or focus-of-expansion vectors:
    both coplanarity and parallelism survive the projective map K). Groups are numbered
    from 1 in the text.
    """
    units = [_unit(np.asarray(g, dtype=float)) for g in groups]
    everything = np.vstack(units)
    causes: list[str] = []
    spread = _plane_deviation_deg(everything)
    if spread < 10.0:
        causes.append(
            f"the translations of all {len(units)} groups lie within {spread:.1f} degrees of one plane"
            " (a stage that moves in one plane cannot calibrate)"
        )
    for direction in units[0]:
        if all(any(_parallel(direction, d, tol_deg) for d in g) for g in units[1:]) and len(units) > 1:
            causes.append("every group contains the same translation direction")
            break
    distinct: list[np.ndarray] = []
    for d in everything:
        if not any(_parallel(d, seen, tol_deg) for seen in distinct):
            distinct.append(d)
    if len(distinct) <= 3:
        causes.append(
            f"only {len(distinct)} distinct translation directions are used (the stage's own axes"
            " alone give rank 3): oblique, combined-axis directions are needed"
        )
    if not causes:
        for i, j in combinations(range(len(units)), 2):
            if _plane_deviation_deg(np.vstack([units[i], units[j]])) < tol_deg:
                causes.append(f"the translations of groups {i + 1} and {j + 1} are coplanar")
    return causes


@dataclass(frozen=True)
class Observability:
    """How well a motion set constrains the intrinsics.

    ``figure`` is the 5th singular value of the stacked constraint rows divided by the 1st
    (0 for a degenerate set; good designs are above 0.1). ``rank`` counts the non-trivial
    singular values above ``rank_tol`` relative to the largest (5 is needed).
    """

    figure: float
    rank: int
    singular_values: np.ndarray
    pair_count: int
    causes: list[str] = field(default_factory=list)

    @property
    def missing_groups(self) -> int:
        return max(REQUIRED_RANK - self.rank, 0)

    def require(self, min_figure: float = DEFAULT_MIN_FIGURE) -> Observability:
        """Return self, or raise DegenerateMotionError saying what is wrong."""
        raise_if_degenerate(self, min_figure)
        return self


def figure_and_rank(singular_values: np.ndarray, rank_tol: float) -> tuple[float, int]:
    """(s5 / s1, non-trivial rank) from the singular values of a stack of constraint rows."""
    padded = np.zeros(6)
    padded[: len(singular_values)] = singular_values
    if padded[0] == 0:
        return 0.0, 0
    rank = int(np.sum(padded[:REQUIRED_RANK] > rank_tol * padded[0]))
    return float(padded[REQUIRED_RANK - 1] / padded[0]), rank


def observability(groups: Sequence[np.ndarray], orthogonality_tol_deg: float = 0.5, rank_tol: float = 1e-6) -> Observability:
    """Proposition 2 for stage directions: ``groups`` is a sequence of (2, 3) or (3, 3)
    arrays, the translation directions (any length, stage coordinates) of each group.

    Raises ValueError when a group's translations are not mutually orthogonal within
    ``orthogonality_tol_deg`` or a translation has zero length.
    """
    arrays = [np.asarray(g, dtype=float).reshape(-1, 3) for g in groups]
    for number, g in enumerate(arrays, start=1):
        if np.any(np.linalg.norm(g, axis=1) == 0):
            raise ValueError(f"group {number} has a zero-length translation")
    units = [_unit(g) for g in arrays]
    index = group_pair_indices([len(g) for g in units])
    first = np.array([units[g][i] for g, i, _ in index]).reshape(-1, 3)
    second = np.array([units[g][j] for g, _, j in index]).reshape(-1, 3)
    cosines = np.abs(np.sum(first * second, axis=1))
    worst = int(np.argmax(cosines)) if len(cosines) else 0
    if len(cosines) and cosines[worst] > np.sin(np.radians(orthogonality_tol_deg)):
        angle = np.degrees(np.arccos(np.clip(cosines[worst], 0, 1)))
        raise ValueError(
            f"the translations of group {index[worst][0] + 1} are {angle:.2f} degrees from orthogonal;"
            f" make them orthogonal within {orthogonality_tol_deg} degrees"
        )
    singular_values = np.linalg.svd(pair_constraint_rows(first, second), compute_uv=False)
    figure, rank = figure_and_rank(singular_values, rank_tol)
    return Observability(figure, rank, singular_values, len(index), describe_degeneracy(units))


def raise_if_degenerate(report: Observability, min_figure: float = DEFAULT_MIN_FIGURE) -> None:
    """Raise DegenerateMotionError when ``report`` is too few pairs, rank-deficient or
    below ``min_figure``; the message names the causes and the groups still needed."""
    if report.pair_count < REQUIRED_RANK:
        missing = REQUIRED_RANK - report.pair_count
        raise DegenerateMotionError(
            f"{report.pair_count} orthogonal pairs given, at least {REQUIRED_RANK} are needed:"
            f" add {missing} more independent group{'s' if missing > 1 else ''}",
            missing_groups=missing,
        )
    causes = "; ".join(report.causes)
    if report.rank < REQUIRED_RANK:
        missing = report.missing_groups
        raise DegenerateMotionError(
            f"the translations constrain only {report.rank} of the {REQUIRED_RANK} degrees of freedom"
            f" of the intrinsics{': ' + causes if causes else ''}; add at least {missing} more"
            f" group{'s' if missing > 1 else ''} in new directions, not coplanar with the others",
            missing_groups=missing,
        )
    if report.figure < min_figure:
        raise DegenerateMotionError(
            f"the translations are nearly degenerate (observability s5/s1 = {report.figure:.4f}, condition"
            f" number {1.0 / max(report.figure, 1e-300):.0f}; needs s5/s1 >= {min_figure:g})"
            f"{': ' + causes if causes else ''}; add groups in new, well-spread directions",
            missing_groups=1,
        )
