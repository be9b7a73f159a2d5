"""The error budget: beside the statistical 1-sigma (the covariance of the refinement), the
systematic 1-sigma that the stage puts into the intrinsics, propagated through the model.

The refinement takes each frame's stage displacement and the camera's orientation during a
group as exact. They are not: the stage's axis map is known only to its stated uncertainty
(``calib.selfcal.stage_geometry``), each position repeats only to the stage's repeatability,
and the carriage tilts a little while it moves (pitch, yaw and roll error motion). Their
effect on the estimate is the refinement's own sensitivity to each input (the
implicit-function derivative, ``calib.selfcal.refine.input_sensitivities``) times the stated
uncertainty; the terms are independent, so their covariances add.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib.selfcal.refine import LensChoice, RefinedSolution, TranslationGroup, input_sensitivities
from calib.selfcal.stage_geometry import displacement_derivatives

GEOMETRY_TERM = "stage geometry"
REPEATABILITY_TERM = "repeatability"
ROTATION_TERM = "rotation during moves"


@dataclass(frozen=True)
class StageUncertainty:
    """What is not known of the stage, each a 1-sigma: the squareness angles XY, XZ, YZ
    (radians) and the axes' scale errors X, Y, Z (fractions) of its axis map; the
    repeatability of a position along each axis (mm); and the camera's small rotation about
    each of its axes between one frame and the next (radians)."""

    squareness_rad: tuple[float, float, float]
    scale_error: tuple[float, float, float]
    repeatability_mm: float
    rotation_rad: float

    def geometry_sigma(self) -> np.ndarray:
        return np.array([*self.squareness_rad, *self.scale_error], float)


@dataclass(frozen=True)
class ErrorBudget:
    """Per parameter (``names``, the refinement's order): the statistical 1-sigma and each
    systematic term's, with the covariance of all of them together (``total_covariance``)."""

    names: tuple[str, ...]
    statistical: np.ndarray
    terms: dict[str, np.ndarray]
    systematic_covariance: np.ndarray
    total_covariance: np.ndarray

    @property
    def systematic(self) -> np.ndarray:
        return np.sqrt(np.diag(self.systematic_covariance))

    @property
    def total(self) -> np.ndarray:
        return np.sqrt(np.diag(self.total_covariance))


def error_budget(
    groups: Sequence[TranslationGroup],
    solution: RefinedSolution,
    with_distortion: LensChoice,
    uncertainty: StageUncertainty,
    reported_moves_mm: Sequence[np.ndarray] | None = None,
) -> ErrorBudget:
    """The budget of ``solution``, a refinement of ``groups``. ``reported_moves_mm`` are the
    moves as the stage reported them, per group (M, 3), before its axis map was applied (the
    geometry's derivatives are taken there); the groups' own moves when omitted."""
    sensitivities = input_sensitivities(groups, solution, with_distortion)
    names = tuple(solution.std)
    count = len(names)
    reported = (
        [np.asarray(g.moves_mm, float) for g in groups] if reported_moves_mm is None else [np.asarray(m, float) for m in reported_moves_mm]
    )
    geometry = np.zeros((count, 6))
    repeatability = np.zeros((count, count))
    rotation = np.zeros((count, count))
    for move, turn, moves in zip(sensitivities.move, sensitivities.rotation, reported, strict=True):
        # (M, count, 3) x (M, 3, 6): each move's error from the six geometry numbers.
        geometry += np.einsum("kpi,kig->pg", move, displacement_derivatives(moves))
        # A move is the moved position minus the base one: the base position's error enters
        # every move of the group with the opposite sign.
        positions = np.concatenate([-move.sum(axis=0)[None], move])
        repeatability += np.einsum("kpi,kqi->pq", positions, positions)
        rotation += np.einsum("kpi,kqi->pq", turn, turn)
    scaled_geometry = geometry * uncertainty.geometry_sigma()
    covariances = {
        GEOMETRY_TERM: scaled_geometry @ scaled_geometry.T,
        REPEATABILITY_TERM: uncertainty.repeatability_mm**2 * repeatability,
        ROTATION_TERM: uncertainty.rotation_rad**2 * rotation,
    }
    systematic = sum(covariances.values(), np.zeros((count, count)))
    statistical = np.asarray(solution.covariance, float)
    return ErrorBudget(
        names=names,
        statistical=np.sqrt(np.diag(statistical)),
        terms={name: np.sqrt(np.diag(c)) for name, c in covariances.items()},
        systematic_covariance=systematic,
        total_covariance=statistical + systematic,
    )
