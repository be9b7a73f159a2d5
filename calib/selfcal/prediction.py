"""Coarse homographies of stage moves predicted from one tracked group, in place of SIFT.

A camera that only translates sees a plane move by the homography (pixels, base to moved)
H = I - (M t) c^T, where t is the stage move, M = K R takes stage moves to image
directions and c = K^-T n / d is the plane as the base sees it (normal n, distance d). M and
c are known only up to reciprocal scales, which the product never sees. One group with three
independent moves gives both; another group's base, D away from the first in stage
coordinates, sees the plane at d - n^T R D, so its c is c / (1 - c^T M D). Every later
group's moves then have a coarse map from the stage positions alone, as good as the SIFT one
(a pixel or two) without a feature detected: SIFT had been a third of the tracking time.

The prediction ignores lens distortion, as the SIFT homography does, and assumes that the
groups see the same plane; ``tracking.track`` checks the tracks it gives and
``calib.selfcal.sequence`` falls back to SIFT for a frame whose tracks fail the check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.geometry.homography import transfer

# The reference groups' own homographies must be reproduced this well (px, the largest
# difference on a 5 x 5 grid over the image) by the fitted M and c, or nothing is predicted:
# the scene is not one plane seen under pure translation, or the lens bends the image too far
# from any homography (measured: the paper camera 0.1 px; the image benchmark's realistic
# camera, k1 = -0.06 at f = 1400 px over 1920 x 1200, 9-18 px, its other groups' frames
# 5-34 px off).
MAX_FIT_ERROR_PX = 20.0
# At most this relative gap between the two eigenvalues of a homography that a homology has
# equal (a distorting lens's fitted homographies: up to 0.06).
MAX_EIGENVALUE_GAP = 0.1
# A move or base offset is predicted only when it lies in the span of the reference groups'
# moves (a stage whose first groups moved in a plane says nothing of the third direction):
# at most this share of its length outside it.
MAX_OUTSIDE_SPAN = 0.05


@dataclass(frozen=True)
class ReferenceGroup:
    """A tracked group: base position, moves from it (mm) and base -> moved homographies."""

    base_mm: np.ndarray
    moves_mm: np.ndarray
    homographies: list[np.ndarray]


@dataclass(frozen=True)
class MovePredictor:
    """Homographies of any base position and move, from tracked reference groups."""

    directions: np.ndarray  # M (3, 3): image direction per mm of stage move
    plane: np.ndarray  # c (3,) of the first reference group's base
    base_mm: np.ndarray  # that base's position
    span: np.ndarray  # (3, 3) projector onto the stage directions the references moved in
    fit_error_px: float  # how far its maps of the reference frames were from their homographies

    @classmethod
    def from_groups(cls, groups: list[ReferenceGroup], image_size: tuple[int, int]) -> MovePredictor | None:
        """The predictor fitted to the groups (the first one's plane is the reference), or
        None when they are not one plane under pure translation."""
        linear = _linear_fit(groups)
        if linear is None:
            return None
        moves = np.vstack([np.asarray(g.moves_mm, float) for g in groups])
        _, singular, move_basis = np.linalg.svd(moves / np.linalg.norm(moves, axis=1)[:, None])
        # Fewer moves than axes (a group whose moves were dropped) span fewer directions: the
        # basis has a row per axis, the singular values one per move.
        kept = move_basis[: len(singular)][singular > MAX_OUTSIDE_SPAN * singular[0]]
        span = kept.T @ kept
        base_mm = np.asarray(groups[0].base_mm, float)
        width, height = image_size
        grid = np.linspace(0.0, 1.0, 5)
        probes = np.array([[u * (width - 1), v * (height - 1)] for u in grid for v in grid])
        frames = [
            (g.base_mm, move, transfer(H, probes))
            for g in groups
            for move, H in zip(np.asarray(g.moves_mm, float), g.homographies, strict=True)
        ]

        def predicted(parameters: np.ndarray, error_px: float = 0.0) -> MovePredictor:
            return cls(parameters[:9].reshape(3, 3) @ span, parameters[9:], base_mm, span, error_px)

        def misfit(parameters: np.ndarray) -> np.ndarray:
            model = predicted(parameters)
            return np.concatenate([(transfer(model._homography(base, move), probes) - seen).ravel() for base, move, seen in frames])

        # The linear solution fits the homographies' algebra; the pixels they map are fitted
        # next, which spreads a lens's bending over the image (the realistic benchmark camera:
        # 60-170 px off before, 9-18 px after).
        start = np.concatenate(linear)
        if not np.all(np.isfinite(misfit(start))):
            return None  # a probe mapped to infinity: nothing like the frames seen
        # Imported where it is used: scipy.optimize takes 0.15 s to import, which a caller can
        # spend on other work while the first groups are tracked (rig calibrate does).
        from scipy.optimize import least_squares

        fitted = least_squares(misfit, start, method="lm", x_scale="jac").x
        error = float(np.max(np.linalg.norm(misfit(fitted).reshape(-1, 2), axis=1)))
        if not np.isfinite(error) or error > MAX_FIT_ERROR_PX:
            return None
        return predicted(fitted, error)

    def homography(self, base_mm: np.ndarray, move_mm: np.ndarray) -> np.ndarray | None:
        """The base -> moved homography of ``move_mm`` from a base at ``base_mm``, or None when
        the move or the base's offset leaves the directions the reference groups moved in."""
        offset = np.asarray(base_mm, float) - self.base_mm
        move = np.asarray(move_mm, float)
        for vector in (offset, move):
            if np.linalg.norm(vector - self.span @ vector) > MAX_OUTSIDE_SPAN * max(float(np.linalg.norm(vector)), 1e-9):
                return None
        return self._homography(base_mm, move)

    def _homography(self, base_mm: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
        plane = self.plane / (1.0 - self.plane @ self.directions @ (np.asarray(base_mm, float) - self.base_mm))
        return np.eye(3) - np.outer(self.directions @ np.asarray(move_mm, float), plane)


def _linear_fit(groups: list[ReferenceGroup]) -> tuple[np.ndarray, np.ndarray] | None:
    """(M (9,), c (3,)) solved linearly from the groups' homographies, or None when one of
    them is not near a homology. Each group gives its plane's direction and M t per move up
    to a scale of its own (the length of its c); the first group's scale is 1, and M with the
    other groups' scales s_g solves M t - s_g u = 0, u the measured M t / s_g."""
    if not groups:
        return None
    rows: list[np.ndarray] = []
    right: list[float] = []
    planes: list[np.ndarray] = []
    scales = len(groups) - 1
    for index, group in enumerate(groups):
        found = [_rank_one_part(H) for H in group.homographies]
        differences = [d for d in found if d is not None]
        if len(differences) < len(found):
            return None
        # Each difference H - I is -(M t) c^T: they share the row direction c.
        _, _, basis = np.linalg.svd(np.vstack(differences))
        plane = basis[0] if index == 0 else basis[0] * np.sign(basis[0] @ planes[0])
        planes.append(plane)
        for move, difference in zip(np.asarray(group.moves_mm, float), differences, strict=True):
            measured = -difference @ plane  # M t, times the group's own scale
            for axis in range(3):
                row = np.zeros(9 + scales)
                row[3 * axis : 3 * axis + 3] = move
                if index == 0:
                    right.append(measured[axis])
                else:
                    row[9 + index - 1] = -measured[axis]
                    right.append(0.0)
                rows.append(row)
    solution = np.linalg.lstsq(np.array(rows), np.array(right), rcond=None)[0]
    return solution[:9], planes[0]


def _rank_one_part(H: np.ndarray) -> np.ndarray | None:
    """a b^T of H written as lambda (I + a b^T), a planar homology, lambda its repeated
    eigenvalue; None when no two of its eigenvalues are close enough to be that pair."""
    eigenvalues = np.linalg.eigvals(H)
    pairs = [(abs(eigenvalues[i] - eigenvalues[j]), i, j) for i in range(3) for j in range(i + 1, 3)]
    gap, i, j = min(pairs)
    repeated = (eigenvalues[i] + eigenvalues[j]) / 2
    if abs(repeated.imag) > 1e-3 * abs(repeated) or gap > MAX_EIGENVALUE_GAP * abs(repeated):
        return None
    return H / repeated.real - np.eye(3)
