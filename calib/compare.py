"""Two calibrations of one camera compared where it matters: in the image.

The difference of two models is how far apart they put the image of the same ray, over a
grid spanning the image (mrcal's projection difference, without its fitted rotation: a
rotation would hide exactly the principal-point drift a lab looks for after a bump). What
the uncertainties allow is the 1-sigma of that projection under each model's covariance
(mrcal's projection uncertainty), combined as independent: two models agree when the
difference stays within 3 of those sigmas everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib.camera import (
    PARAMETER_NAMES,
    CameraModel,
    camera_matrix,
    intrinsic_parameters,
    project,
)
from calib.errors import IncomparableModelsError

CONSISTENT_SIGMAS = 3.0


def image_grid(image_size: tuple[int, int], columns: int = 24) -> np.ndarray:
    """(rows, columns, 2) pixel positions spanning the image edge to edge, square cells."""
    width, height = image_size
    rows = max(2, round(columns * height / width))
    u = np.linspace(0.0, width - 1.0, columns)
    v = np.linspace(0.0, height - 1.0, rows)
    return np.stack(np.meshgrid(u, v), axis=-1)


def projection_difference(a: CameraModel, b: CameraModel, grid: np.ndarray) -> np.ndarray:
    """(rows, columns) pixels between where ``a`` and ``b`` image the ray that ``a`` sees at
    each grid pixel."""
    rays = a.rays(grid.reshape(-1, 2))
    points = np.column_stack([rays, np.ones(len(rays))])
    moved = b.project(points)
    return np.linalg.norm(moved - grid.reshape(-1, 2), axis=1).reshape(grid.shape[:2])


def _with_parameters(model: CameraModel, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    named = dict(zip(model.parameter_names, values, strict=True))
    K = camera_matrix(named["fu"], named["fv"], named["skew"], named["u0"], named["v0"])
    distortion = np.array(model.distortion, float).copy()
    for index, name in enumerate(model.coefficient_names):
        if name in named:
            distortion[index] = named[name]
    return K, distortion


def _parameter_values(model: CameraModel) -> np.ndarray:
    d = np.asarray(model.distortion, float)
    known = dict(zip(PARAMETER_NAMES, intrinsic_parameters(model.K), strict=True))
    known.update(zip(model.coefficient_names, d, strict=False))
    return np.array([known[name] for name in model.parameter_names], float)


def projection_uncertainty(model: CameraModel, grid: np.ndarray) -> np.ndarray:
    """(rows, columns) 1-sigma (pixels, the worst direction) of where ``model`` projects the
    ray it sees at each grid pixel, from its covariance; zeros without one."""
    if model.covariance is None or not model.parameter_names:
        return np.zeros(grid.shape[:2])
    rays = model.rays(grid.reshape(-1, 2))
    points = np.column_stack([rays, np.ones(len(rays))])
    values = _parameter_values(model)
    jacobian = np.empty((len(points), 2, len(values)))
    for index, value in enumerate(values):
        step = 1e-6 * max(abs(value), 1.0)
        shifted = []
        for sign in (1.0, -1.0):
            trial = values.copy()
            trial[index] = value + sign * step
            K_trial, distortion_trial = _with_parameters(model, trial)
            shifted.append(project(K_trial, points, distortion_trial, model.lens_model))
        jacobian[:, :, index] = (shifted[0] - shifted[1]) / (2.0 * step)
    covariance = np.einsum("nip,pq,njq->nij", jacobian, np.asarray(model.covariance, float), jacobian)
    worst = np.linalg.eigvalsh(covariance)[:, -1]
    return np.sqrt(np.maximum(worst, 0.0)).reshape(grid.shape[:2])


@dataclass(frozen=True)
class Comparison:
    """``difference_px`` and ``allowed_px`` (1-sigma of the difference) over ``grid``."""

    grid: np.ndarray
    difference_px: np.ndarray
    allowed_px: np.ndarray

    @property
    def ratio(self) -> np.ndarray:
        """Difference in sigmas (inf where neither model has an uncertainty)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.allowed_px > 0, self.difference_px / self.allowed_px, np.inf)

    @property
    def consistent(self) -> bool:
        return bool(np.all(self.ratio <= CONSISTENT_SIGMAS))

    @property
    def median_px(self) -> float:
        return float(np.median(self.difference_px))

    @property
    def max_px(self) -> float:
        return float(self.difference_px.max())

    @property
    def max_sigmas(self) -> float:
        """The largest difference over the image in sigmas, where an uncertainty exists (0 where none does)."""
        finite = self.ratio[np.isfinite(self.ratio)]
        return float(finite.max(initial=0.0))

    def verdict(self) -> str:
        worst = np.unravel_index(int(np.argmax(self.difference_px)), self.difference_px.shape)
        where = self.grid[worst]
        text = (
            f"projections differ by {self.median_px:.4f} px (median) and at most {self.max_px:.4f} px"
            f" (at pixel {where[0]:.0f}, {where[1]:.0f})"
        )
        if not np.any(self.allowed_px > 0):
            return text + "; neither model has an uncertainty to judge it by"
        outside = float(np.mean(self.ratio > CONSISTENT_SIGMAS))
        if outside == 0.0:
            return text + f", within {CONSISTENT_SIGMAS:g} sigma of their uncertainty everywhere: consistent"
        return (
            text + f"; beyond {CONSISTENT_SIGMAS:g} sigma of their uncertainty over {100 * outside:.0f}% of the image"
            f" (up to {self.max_sigmas:.1f} sigma): not consistent"
        )


def compare(a: CameraModel, b: CameraModel, columns: int = 24) -> Comparison:
    """Projection difference of ``a`` and ``b`` over ``a``'s image, beside what their
    uncertainties allow (independent models: the sigmas add in quadrature)."""
    if tuple(a.image_size) != tuple(b.image_size):
        raise IncomparableModelsError(f"the models are for different image sizes ({a.image_size} and {b.image_size}); compare one camera's")
    grid = image_grid(a.image_size, columns)
    allowed = np.hypot(projection_uncertainty(a, grid), projection_uncertainty(b, grid))
    return Comparison(grid, projection_difference(a, b, grid), allowed)


def parameter_table(
    names: Sequence[str], a: dict[str, float], b: dict[str, float], std_a: dict[str, float], std_b: dict[str, float]
) -> list[tuple[str, float, float, float, float]]:
    """(name, a, b, a - b, sigma of a - b) per parameter, the halves taken as independent."""
    return [(n, a[n], b[n], a[n] - b[n], float(np.hypot(std_a.get(n, 0.0), std_b.get(n, 0.0)))) for n in names]
