"""Normal equations of the refinement with its points eliminated, and the solver built on them.

Each point's two unknowns touch only the few unknowns before ``point_start`` (intrinsics,
distortion, rotation, planes) and themselves, so J^T J is a small dense block, a sparse
cross block and one 2x2 block per point. Eliminating the points by the Schur complement
leaves a system of the size of the unknowns before them, and every step costs time linear in
the observations: no dense Jacobian, no sparse one and no iterative inner solver. (scipy's
``least_squares`` solved the same steps with ``lsmr``, whose iterations grew with the number of
groups.) The covariance and the input sensitivities come from the same system.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from calib.errors import CalibrationError


def _inverse_point_blocks(point_blocks: np.ndarray, damping: float) -> np.ndarray:
    """(P, 2, 2) inverses of the points' damped 2x2 normal blocks, in closed form."""
    blocks = point_blocks + damping * np.eye(2)
    determinant = blocks[:, 0, 0] * blocks[:, 1, 1] - blocks[:, 0, 1] ** 2
    if np.any(determinant <= 1e-12 * np.maximum(blocks[:, 0, 0] * blocks[:, 1, 1], 1e-300)):
        raise CalibrationError("a point of the refinement is not fixed by its observations (seen once, or along its ray)")
    inverse = np.empty_like(blocks)
    inverse[:, 0, 0] = blocks[:, 1, 1] / determinant
    inverse[:, 1, 1] = blocks[:, 0, 0] / determinant
    inverse[:, 0, 1] = inverse[:, 1, 0] = -blocks[:, 0, 1] / determinant
    return inverse


def _covariance(factor: tuple[np.ndarray, bool], column_norms: np.ndarray, size: int, variance: float, count: int) -> np.ndarray:
    """variance (J^T J)^-1 for the first ``count`` unknowns, from the factor of the reduced
    (scaled, undamped) system of ``size`` unknowns."""
    selector = np.zeros((size, count))
    selector[:count, :count] = np.eye(count)
    inverse_columns = scipy.linalg.cho_solve(factor, selector)[:count]
    scale = 1.0 / column_norms[:count]
    return variance * inverse_columns * np.outer(scale, scale)


class BlockStructure:
    """Which group's plane and which point each observation (two residual rows) touches;
    the unknowns are ordered globals, then 3 per group's plane, then 2 per point.
    Observations come group by group, and each group's points are numbered together."""

    def __init__(self, group: np.ndarray, point: np.ndarray, group_count: int, point_count: int) -> None:
        self.group, self.point = np.asarray(group), np.asarray(point)
        self.group_count, self.point_count = group_count, point_count
        if np.any(np.diff(self.group) < 0):
            raise ValueError("observations must come group by group")
        point_group = np.zeros(point_count, int)
        point_group[self.point] = self.group
        if np.any(np.diff(point_group) < 0):
            raise ValueError("each group's points must be numbered together")
        self.point_group = point_group
        groups = np.arange(group_count)
        self.observation_ranges = list(
            zip(np.searchsorted(self.group, groups), np.searchsorted(self.group, groups, side="right"), strict=True)
        )
        self.point_ranges = list(zip(np.searchsorted(point_group, groups), np.searchsorted(point_group, groups, side="right"), strict=True))
        self._by_point = scipy.sparse.csr_matrix(
            (np.ones(len(self.point)), (self.point, np.arange(len(self.point)))), shape=(point_count, len(self.point))
        )
        self._by_point_of_group = [
            self._by_point[first:last, start:stop]
            for (start, stop), (first, last) in zip(self.observation_ranges, self.point_ranges, strict=True)
        ]

    def by_point(self, values: np.ndarray) -> np.ndarray:
        """Per-observation values (n, ...) summed over each point's observations."""
        return np.asarray(self._by_point @ values.reshape(len(values), -1)).reshape((self.point_count, *values.shape[1:]))

    def by_point_in_group(self, group: int, values: np.ndarray) -> np.ndarray:
        """Values (n_group, ...) of one group's observations summed over each of its points."""
        matrix = self._by_point_of_group[group]
        return np.asarray(matrix @ values.reshape(len(values), -1)).reshape((matrix.shape[0], *values.shape[1:]))

    def by_group(self, values: np.ndarray) -> np.ndarray:
        """Per-observation values (n, ...) summed over each group's observations."""
        return np.array([values[start:stop].sum(axis=0) for start, stop in self.observation_ranges])


class BlockSystem:
    """The damped normal equations of one Jacobian, built from its dense per-observation
    blocks (globals (n, 2, Gc), own plane (n, 2, 3), own point (n, 2, 2)) a group at a time,
    without forming a sparse matrix, with every point eliminated (batched and per-group matrix
    products, no einsum). Columns are scaled to unit norm so that pixel-scale and plane-scale
    unknowns do not ruin the conditioning."""

    def __init__(self, structure: BlockStructure, blocks: tuple[np.ndarray, np.ndarray, np.ndarray], residuals: np.ndarray) -> None:
        global_block, plane_block, point_block = blocks
        self.structure = s = structure
        self.global_count = gc = global_block.shape[2]
        ranges = s.observation_ranges
        norms_global = np.sqrt(sum(np.square(global_block[start:stop]).sum(axis=(0, 1)) for start, stop in ranges))
        norms_plane = np.sqrt(s.by_group((plane_block**2).sum(axis=1)))  # (G, 3)
        norms_point = np.sqrt(s.by_point((point_block**2).sum(axis=1)))  # (P, 2)
        self.column_norms = np.concatenate([norms_global, norms_plane.ravel(), norms_point.ravel()])
        if np.any(self.column_norms == 0):
            raise CalibrationError("an unknown of the refinement touches no observation")
        self.point_start = gc + 3 * s.group_count
        # The globals-and-planes block U (planes couple only with the globals), each point's
        # cross block C (2 x (globals + own plane)) and 2x2 block B, and the gradient, a group
        # at a time: the scaled blocks of every observation at once were 55 MB at 96 frames.
        self.upper = np.zeros((self.point_start, self.point_start))
        self.cross = np.zeros((s.point_count, 2, gc + 3))
        self.point_blocks = np.zeros((s.point_count, 2, 2))
        gradient_global = np.zeros(gc)
        gradient_planes = np.zeros((s.group_count, 3))
        gradient_points = np.zeros((s.point_count, 2))
        for group, (start, stop) in enumerate(ranges):
            own, q = self._scaled_group(blocks, group)
            r = residuals[2 * start : 2 * stop].reshape(-1, 2, 1)
            rows = own.reshape(-1, gc + 3)
            normal = rows.T @ rows
            planes = slice(gc + 3 * group, gc + 3 * group + 3)
            self.upper[:gc, :gc] += normal[:gc, :gc]
            self.upper[:gc, planes] = normal[:gc, gc:]
            self.upper[planes, :gc] = normal[gc:, :gc]
            self.upper[planes, planes] = normal[gc:, gc:]
            q_t = q.transpose(0, 2, 1)
            points = slice(*s.point_ranges[group])
            self.cross[points] = s.by_point_in_group(group, q_t @ own)
            self.point_blocks[points] = s.by_point_in_group(group, q_t @ q)
            gradient_own = (own * r).sum(axis=(0, 1))
            gradient_global += gradient_own[:gc]
            gradient_planes[group] = gradient_own[gc:]
            gradient_points[points] = s.by_point_in_group(group, (q * r).sum(axis=1))
        self.gradient = np.concatenate([gradient_global, gradient_planes.ravel(), gradient_points.ravel()])

    def _scaled_group(self, blocks: tuple[np.ndarray, np.ndarray, np.ndarray], group: int) -> tuple[np.ndarray, np.ndarray]:
        """One group's observations' globals-and-plane rows (n_group, 2, Gc + 3) and point rows
        (n_group, 2, 2), their columns scaled to unit norm."""
        global_block, plane_block, point_block = blocks
        start, stop = self.structure.observation_ranges[group]
        gc = self.global_count
        planes = self.column_norms[gc + 3 * group : gc + 3 * group + 3]
        own = np.concatenate([global_block[start:stop] / self.column_norms[:gc], plane_block[start:stop] / planes], axis=2)
        point_norms = self.column_norms[self.point_start :].reshape(-1, 2)
        return own, point_block[start:stop] / point_norms[self.structure.point[start:stop]][:, None, :]

    def factor_with(self, damping: float) -> None:
        s, gc = self.structure, self.global_count
        inverse = _inverse_point_blocks(self.point_blocks, damping)
        self.inverse_blocks = inverse
        self.eliminating = inverse @ self.cross  # B^-1 C, (P, 2, Gc + 3)
        reduced = self.upper.copy()
        for group, (start, stop) in enumerate(s.point_ranges):
            # The sum over the group's points of C^T B^-1 C, as one product of stacked rows.
            eliminated = self.cross[start:stop].reshape(-1, gc + 3).T @ self.eliminating[start:stop].reshape(-1, gc + 3)
            planes = slice(gc + 3 * group, gc + 3 * group + 3)
            reduced[:gc, :gc] -= eliminated[:gc, :gc]
            reduced[:gc, planes] -= eliminated[:gc, gc:]
            reduced[planes, :gc] -= eliminated[gc:, :gc]
            reduced[planes, planes] -= eliminated[gc:, gc:]
        reduced[np.diag_indices_from(reduced)] += damping
        try:
            self.factor = scipy.linalg.cho_factor(reduced)
        except np.linalg.LinAlgError as error:
            raise CalibrationError("the refinement's Jacobian is rank deficient; the motion set does not fix all unknowns") from error

    def solve_scaled(self, right: np.ndarray) -> np.ndarray:
        """(J_s^T J_s + damping I)^-1 right, in the scaled unknowns."""
        s, gc = self.structure, self.global_count
        top, points = right[: self.point_start], right[self.point_start :].reshape(-1, 2, 1)
        per_point = (self.eliminating * points).sum(axis=1)  # C^T B^-1 b_p, (P, Gc + 3)
        reduced = top.copy()
        for group, (start, stop) in enumerate(s.point_ranges):
            summed = per_point[start:stop].sum(axis=0)
            reduced[:gc] -= summed[:gc]
            reduced[gc + 3 * group : gc + 3 * group + 3] -= summed[gc:]
        solution_top = scipy.linalg.cho_solve(self.factor, reduced)
        own = np.concatenate(
            [np.broadcast_to(solution_top[:gc], (s.point_count, gc)), solution_top[gc:].reshape(-1, 3)[s.point_group]], axis=1
        )
        coupled = self.cross @ own[:, :, None]  # (P, 2, 1)
        solution_points = self.inverse_blocks @ (points - coupled)
        return np.concatenate([solution_top, solution_points.ravel()])

    def covariance(self, variance: float, count: int) -> np.ndarray:
        """variance (J^T J)^-1 for the first ``count`` unknowns (factor with damping 0 first)."""
        return _covariance(self.factor, self.column_norms, self.point_start, variance, count)

    def influence(
        self,
        blocks: tuple[np.ndarray, np.ndarray, np.ndarray],
        derivatives: np.ndarray,
        column_block: np.ndarray,
        block_count: int,
        count: int,
    ) -> np.ndarray:
        """(count, block_count * k): the error of the first ``count`` unknowns, to first order,
        per unit of error in each input the model takes as exact: (J^T J)^-1 J^T D, the
        least-squares fit of J dx = D. D is given per observation, (n, 2, k) in its block of
        k input columns ``column_block`` (n,); ``blocks`` are the Jacobian's this system was
        built from, and it is factored with damping 0 first.

        The points are eliminated observation by observation: the reduced right-hand side
        is the sum of (own - q B^-1 C)^T D over the observations (own the observation's
        globals-and-plane rows, q its point's), a group at a time, so neither J^T D (dense,
        160 MB for the error budget of 96 frames) nor a sparse Jacobian is formed."""
        s, gc = self.structure, self.global_count
        k = derivatives.shape[2]
        right = np.zeros((self.point_start, block_count, k))
        for group, (start, stop) in enumerate(s.observation_ranges):
            own, q = self._scaled_group(blocks, group)
            net = own - q @ self.eliminating[s.point[start:stop]]
            contribution = net.transpose(0, 2, 1) @ derivatives[start:stop]  # (n_group, Gc + 3, k)
            blocks_seen = column_block[start:stop]
            planes = slice(gc + 3 * group, gc + 3 * group + 3)
            for block in np.unique(blocks_seen):
                total = contribution[blocks_seen == block].sum(axis=0)
                right[:gc, block] += total[:gc]
                right[planes, block] += total[gc:]
        solution = scipy.linalg.cho_solve(self.factor, right.reshape(self.point_start, -1))[:count]
        return solution / self.column_norms[:count, None]


@dataclass(frozen=True)
class Solution:
    x: np.ndarray
    residuals: np.ndarray
    # The normal equations of the last Jacobian, damped by the last damping (refactor with 0
    # for a covariance): at x, or where the converged last step started, which moved the
    # unknowns too little to change the Jacobian (a Jacobian is not built only to confirm).
    system: BlockSystem
    evaluations: int


# Damping (of unit-scaled columns) below which a step is taken as Gauss-Newton's own.
UNDAMPED = 1e-4


def levenberg_marquardt(
    residuals: Callable[[np.ndarray], np.ndarray],
    jacobian_blocks: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    x0: np.ndarray,
    structure: BlockStructure,
    tolerance: float = 1e-10,
    max_iterations: int = 100,
    converged_step_sigmas: float | None = None,
) -> Solution:
    """Minimise |residuals(x)|^2 by Levenberg-Marquardt with Marquardt's scaling (unit
    column norms) and Nielsen's damping update, every step solved exactly by the Schur
    complement. ``jacobian_blocks`` gives the Jacobian as ``BlockSystem`` takes it. Stops
    when a step changes the cost by less than ``tolerance`` of it or moves the scaled
    unknowns by less than ``tolerance`` of their size.

    With ``converged_step_sigmas`` it also stops after a nearly undamped step that moved
    every combination of the unknowns by less than that many of its 1-sigma: its cost
    decrease, in units of the residual variance, is that length squared, and Gauss-Newton
    leaves an error of the order of the last step's square (measured on the self-calibration:
    steps of 0.04 then 0.0002 sigma). The step that would only confirm it is not taken."""
    x = np.asarray(x0, float).copy()
    r = residuals(x)
    cost = float(r @ r)
    evaluations = 1
    damping, growth = 1e-6, 2.0
    system = BlockSystem(structure, jacobian_blocks(x), r)
    system.factor_with(damping)
    for _ in range(max_iterations):
        gradient = system.gradient
        step_scaled = -system.solve_scaled(gradient)
        step = step_scaled / system.column_norms
        x_new = x + step
        r_new = residuals(x_new)
        evaluations += 1
        cost_new = float(r_new @ r_new)
        # The cost the linear model predicts to lose: -(2 g.s + s.J^T J s) = s.(damping s - g).
        predicted = float(step_scaled @ (damping * step_scaled - gradient))
        gain = (cost - cost_new) / predicted if predicted > 0 else -1.0
        small_step = np.linalg.norm(step_scaled) <= tolerance * (np.linalg.norm(x * system.column_norms) + tolerance)
        if gain > 0:
            converged = cost - cost_new <= tolerance * cost or small_step
            if converged_step_sigmas is not None and damping <= UNDAMPED:
                residual_variance = cost_new / max(len(r_new) - len(x), 1)
                converged |= cost - cost_new <= converged_step_sigmas**2 * residual_variance
            x, r, cost = x_new, r_new, cost_new
            if converged:
                break
            damping *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            growth = 2.0
            system = BlockSystem(structure, jacobian_blocks(x), r)
            system.factor_with(damping)
        else:
            if small_step:
                break
            damping *= growth
            growth *= 2.0
            system.factor_with(damping)
    return Solution(x, r, system, evaluations)
