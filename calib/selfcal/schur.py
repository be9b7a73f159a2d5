"""Normal equations of the refinement with its points eliminated, and the solver built on them.

Each point's two unknowns touch only the few unknowns before ``point_start`` (intrinsics,
distortion, rotation, planes) and themselves, so J^T J is a small dense block, a sparse
cross block and one 2x2 block per point. Eliminating the points by the Schur complement
leaves a system of the size of the unknowns before them, and every step costs time linear in
the observations: no dense Jacobian and no iterative inner solver. (scipy's ``least_squares``
solved the same steps with ``lsmr``, whose iterations grew with the number of groups.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from calib.errors import CalibrationError


class ReducedSystem:
    """J^T J (optionally Levenberg-Marquardt damped) with the points eliminated.

    Columns are scaled to unit norm first so that pixel-scale and plane-scale unknowns do not
    ruin the conditioning; ``damping`` adds that multiple of the (unit) diagonal."""

    def __init__(self, jacobian: scipy.sparse.spmatrix, point_start: int, damping: float = 0.0) -> None:
        # Scaled in one copy of the values (the Jacobian of 96 frames is 30 MB a copy).
        scaled = scipy.sparse.csr_matrix(jacobian, copy=True)
        column_norms = np.sqrt(np.bincount(scaled.indices, weights=scaled.data**2, minlength=scaled.shape[1]))
        if np.any(column_norms == 0):
            raise CalibrationError("an unknown of the refinement touches no observation")
        self.column_norms = column_norms
        self.point_start = point_start
        scaled.data /= column_norms[scaled.indices]
        self.scaled = scaled.tocsc()
        del scaled
        globals_part = self.scaled[:, :point_start]
        points_part = self.scaled[:, point_start:]
        self.global_normal = (globals_part.T @ globals_part).toarray()
        self.cross = (points_part.T @ globals_part).tocsr()  # (2P, G), sparse: a point sees its own plane
        point_normal = (points_part.T @ points_part).tocsr()
        first = np.arange(0, point_normal.shape[0], 2)
        self.point_blocks = np.empty((len(first), 2, 2))
        self.point_blocks[:, 0, 0] = np.asarray(point_normal[first, first]).ravel()
        self.point_blocks[:, 0, 1] = self.point_blocks[:, 1, 0] = np.asarray(point_normal[first, first + 1]).ravel()
        self.point_blocks[:, 1, 1] = np.asarray(point_normal[first + 1, first + 1]).ravel()
        self.factor_with(damping)

    def factor_with(self, damping: float) -> None:
        """Factor J_s^T J_s + damping I (the solves and covariances then use it)."""
        blocks = self.point_blocks + damping * np.eye(2)
        determinant = blocks[:, 0, 0] * blocks[:, 1, 1] - blocks[:, 0, 1] ** 2
        if np.any(determinant <= 1e-12 * np.maximum(blocks[:, 0, 0] * blocks[:, 1, 1], 1e-300)):
            raise CalibrationError("a point of the refinement is not fixed by its observations (seen once, or along its ray)")
        inverse = np.empty_like(blocks)
        inverse[:, 0, 0] = blocks[:, 1, 1] / determinant
        inverse[:, 1, 1] = blocks[:, 0, 0] / determinant
        inverse[:, 0, 1] = inverse[:, 1, 0] = -blocks[:, 0, 1] / determinant
        size = 2 * len(inverse)
        self.inverse_blocks = scipy.sparse.csr_matrix(
            (inverse.ravel(), np.repeat(np.arange(size).reshape(-1, 2), 2, axis=0).ravel(), np.arange(0, 2 * size + 1, 2)),
            shape=(size, size),
        )
        eliminated = (self.cross.T @ (self.inverse_blocks @ self.cross)).toarray()
        reduced = self.global_normal + damping * np.eye(self.point_start) - eliminated
        try:
            self.factor = scipy.linalg.cho_factor(reduced)
        except np.linalg.LinAlgError as error:
            raise CalibrationError("the refinement's Jacobian is rank deficient; the motion set does not fix all unknowns") from error

    def solve_scaled(self, right: np.ndarray) -> np.ndarray:
        """(J_s^T J_s + damping I)^-1 right, in the scaled unknowns; ``right`` (unknowns,) or (unknowns, k)."""
        globals_right, points_right = right[: self.point_start], right[self.point_start :]
        reduced_right = globals_right - self.cross.T @ (self.inverse_blocks @ points_right)
        globals_solution = scipy.linalg.cho_solve(self.factor, reduced_right)
        points_solution = self.inverse_blocks @ (points_right - self.cross @ globals_solution)
        return np.concatenate([globals_solution, points_solution])

    def covariance(self, variance: float, count: int) -> np.ndarray:
        """variance (J^T J)^-1 for the first ``count`` unknowns."""
        selector = np.zeros((self.point_start, count))
        selector[:count, :count] = np.eye(count)
        inverse_columns = scipy.linalg.cho_solve(self.factor, selector)[:count]
        scale = 1.0 / self.column_norms[:count]
        return variance * inverse_columns * np.outer(scale, scale)

    def influence(self, model_derivatives: np.ndarray | scipy.sparse.spmatrix, count: int) -> np.ndarray:
        """(count, k): the error of the first ``count`` unknowns, to first order, per unit of
        error in each of k inputs the model takes as exact, given how the model's pixels
        depend on them (rows, k): (J^T J)^-1 J^T D, the least-squares fit of J dx = D."""
        # Kept sparse: (unknowns, k) dense was 160 MB for the error budget of 96 frames.
        right = scipy.sparse.csr_matrix(self.scaled.T @ scipy.sparse.csr_matrix(model_derivatives))
        globals_right, points_right = right[: self.point_start].toarray(), right[self.point_start :]
        eliminated = self.cross.T @ (self.inverse_blocks @ points_right)
        reduced_right = globals_right - (eliminated.toarray() if scipy.sparse.issparse(eliminated) else eliminated)
        solution = scipy.linalg.cho_solve(self.factor, reduced_right)[:count]
        return solution / self.column_norms[:count, None]


@dataclass(frozen=True)
class Solution:
    x: np.ndarray
    residuals: np.ndarray
    system: ReducedSystem  # at x, damped by the last damping: refactor with 0 for a covariance
    evaluations: int


def levenberg_marquardt(
    residuals: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], scipy.sparse.spmatrix],
    x0: np.ndarray,
    point_start: int,
    tolerance: float = 1e-10,
    max_iterations: int = 100,
) -> Solution:
    """Minimise |residuals(x)|^2 by Levenberg-Marquardt with Marquardt's scaling (unit
    column norms) and Nielsen's damping update, every step solved exactly by the Schur
    complement. Stops when a step changes the cost by less than ``tolerance`` of it or moves
    the scaled unknowns by less than ``tolerance`` of their size."""
    x = np.asarray(x0, float).copy()
    r = residuals(x)
    cost = float(r @ r)
    evaluations = 1
    damping, growth = 1e-6, 2.0
    system = ReducedSystem(jacobian(x), point_start, damping)
    gradient = system.scaled.T @ r
    for _ in range(max_iterations):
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
            x, r, cost = x_new, r_new, cost_new
            damping *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            growth = 2.0
            system = ReducedSystem(jacobian(x), point_start, damping)
            gradient = system.scaled.T @ r
            if converged:
                break
        else:
            if small_step:
                break
            damping *= growth
            growth *= 2.0
            system.factor_with(damping)
    return Solution(x, r, system, evaluations)
