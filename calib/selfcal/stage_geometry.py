"""The stage's own geometry: how the displacement it reports maps to the one it makes.

The images fix A = K R M (K the intrinsics, R the mount rotation, M the stage's axis map),
8 degrees of freedom, exactly K's 5 and R's 3: an error in M the calibration does not know
goes straight into K, and no residual shows it. So M is given (measured, or the ideal stage
with a stated uncertainty) and the refinement is fed the true displacements M @ readback.

M's columns are the stage's X, Y and Z axes in an orthonormal frame whose x is the stage's X
and whose y lies in the stage's XY plane, each scaled by (1 + scale error): six numbers,
three squareness angles (the deviation from 90 degrees between X and Y, X and Z, Y and Z;
positive when the pair's angle is below 90 degrees) and three scale errors (fractions: a
stage that moves 1.001 mm when told 1 mm has +0.001).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GEOMETRY_NAMES = ("squareness_xy", "squareness_xz", "squareness_yz", "scale_x", "scale_y", "scale_z")


@dataclass(frozen=True)
class StageGeometry:
    """Squareness angles (radians) in the order XY, XZ, YZ and scale errors (fractions) of
    X, Y, Z; or, with ``matrix`` given, that axis map as it is (the angles then unused)."""

    squareness_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    matrix: np.ndarray | None = None

    def axis_map(self) -> np.ndarray:
        """M (3, 3): true displacement = M @ reported displacement (mm, stage axes)."""
        if self.matrix is not None:
            return np.asarray(self.matrix, float)
        xy, xz, yz = self.squareness_rad
        x = np.array([1.0, 0.0, 0.0])
        y = np.array([np.sin(xy), np.cos(xy), 0.0])
        z_x, z_y = np.sin(xz), (np.sin(yz) - np.sin(xy) * np.sin(xz)) / np.cos(xy)
        z = np.array([z_x, z_y, np.sqrt(max(1.0 - z_x**2 - z_y**2, 0.0))])
        return np.column_stack([x, y, z]) * (1.0 + np.asarray(self.scale_error, float))

    def true_displacements(self, reported_mm: np.ndarray) -> np.ndarray:
        """(..., 3) reported displacements (or positions: the map is linear) -> true ones."""
        return np.asarray(reported_mm, float) @ self.axis_map().T

    @property
    def is_ideal(self) -> bool:
        return np.allclose(self.axis_map(), np.eye(3), rtol=0.0, atol=1e-15)


def displacement_derivatives(reported_mm: np.ndarray) -> np.ndarray:
    """(..., 3, 6) derivative of the true displacement M @ d with respect to the six geometry
    numbers (``GEOMETRY_NAMES``) about the ideal stage, for reported displacements d (..., 3).
    First order: the errors are 1e-3 or smaller, so their products are below 1e-6."""
    d = np.asarray(reported_mm, float)
    result = np.zeros((*d.shape[:-1], 3, 6))
    result[..., 0, 0] = d[..., 1]  # XY squareness tilts Y towards X
    result[..., 0, 1] = d[..., 2]  # XZ tilts Z towards X
    result[..., 1, 2] = d[..., 2]  # YZ tilts Z towards Y
    for axis in range(3):
        result[..., axis, 3 + axis] = d[..., axis]
    return result


def geometry_numbers(axis_map: np.ndarray) -> np.ndarray:
    """The six numbers (``GEOMETRY_NAMES``: squareness XY, XZ, YZ in radians, scale errors of
    X, Y, Z as fractions) of any axis map seen through an unknown rotation Q (A = Q M): the
    angles between A's columns and their lengths do not depend on Q."""
    columns = np.asarray(axis_map, float).T
    lengths = np.linalg.norm(columns, axis=1)
    unit = columns / lengths[:, None]
    return np.array([np.arcsin(unit[0] @ unit[1]), np.arcsin(unit[0] @ unit[2]), np.arcsin(unit[1] @ unit[2]), *(lengths - 1.0)])


@dataclass(frozen=True)
class AxisMapFit:
    """The stage's geometry measured from where the camera really was at each position:
    ``numbers`` and ``sigma`` in the order of ``GEOMETRY_NAMES``, the residual of the fit (mm)
    and the number of positions."""

    numbers: np.ndarray
    sigma: np.ndarray
    residual_rms_mm: float
    positions: int

    @property
    def geometry(self) -> StageGeometry:
        n = self.numbers
        return StageGeometry(squareness_rad=(n[0], n[1], n[2]), scale_error=(n[3], n[4], n[5]))


def fit_axis_map(camera_centres_mm: np.ndarray, reported_mm: np.ndarray) -> AxisMapFit:
    """Fit c_i = c + A d_i to measured camera centres (N, 3) in any fixed frame (a board's)
    against the positions the stage reported (N, 3); A = Q M, and the geometry numbers of M
    with their 1-sigma from the residual scatter (least squares, propagated through
    ``geometry_numbers`` by its numerical Jacobian)."""
    centres, reported = np.asarray(camera_centres_mm, float), np.asarray(reported_mm, float)
    if len(centres) < 7:
        raise ValueError(f"{len(centres)} positions cannot fix an axis map and an offset; at least 7 are needed")
    design = np.column_stack([np.ones(len(reported)), reported - reported.mean(axis=0)])
    solution, *_ = np.linalg.lstsq(design, centres, rcond=None)  # (4, 3): offset, then A^T
    residual = centres - design @ solution
    dof = max(len(centres) - 4, 1)
    # The scatter's own 3x3 covariance: a board pose is far less certain along the line of
    # sight than across it, in whatever direction that is in the board's frame.
    scatter = residual.T @ residual / dof
    inverse_normal = np.linalg.inv(design.T @ design)[1:, 1:]
    A = solution[1:].T
    numbers = geometry_numbers(A)
    jacobian = np.zeros((6, 9))
    step = 1e-7
    for index in range(9):
        perturbed = A.copy()
        perturbed.flat[index] += step
        jacobian[:, index] = (geometry_numbers(perturbed) - numbers) / step
    # vec(A) row-major: entry (k, j) is coordinate k's coefficient on reported axis j, and
    # Cov(A[k, j], A[l, m]) = scatter[k, l] * inverse_normal[j, m] (multivariate least squares).
    covariance = jacobian @ np.kron(scatter, inverse_normal) @ jacobian.T
    return AxisMapFit(numbers, np.sqrt(np.diag(covariance)), float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))), len(centres))
