"""Cross-validation (as mrcal does it): the same tracks calibrated as two disjoint halves of
the groups, whose difference should stay within their combined uncertainty."""

from __future__ import annotations

from dataclasses import dataclass

from calib.errors import CalibrationError
from calib.selfcal.refine import RefinedSolution, refine
from calib.selfcal.sequence import SequenceCalibration

MIN_GROUPS_PER_HALF = 4


@dataclass(frozen=True)
class SplitCalibration:
    """The refinement of each half; ``groups_a``/``groups_b`` are the sequence's group numbers."""

    a: RefinedSolution
    b: RefinedSolution
    groups_a: list[int]
    groups_b: list[int]


def calibrate_halves(sequence: SequenceCalibration) -> SplitCalibration:
    """Refine the even and the odd groups separately, each from the full refinement (so both
    halves converge to their own optimum, not to a seed's bias)."""
    count = len(sequence.observations)
    if count < 2 * MIN_GROUPS_PER_HALF:
        raise CalibrationError(
            f"--split needs at least {2 * MIN_GROUPS_PER_HALF} usable groups ({MIN_GROUPS_PER_HALF} per half), this sequence has"
            f" {count}; plan more groups (rig plan selfcal --groups 10)"
        )
    halves = [list(range(0, count, 2)), list(range(1, count, 2))]
    solutions = [
        refine([sequence.observations[i] for i in half], seed=sequence.refined.K, with_distortion=sequence.with_distortion)
        for half in halves
    ]
    numbers = sequence.groups_used or list(range(1, count + 1))
    return SplitCalibration(solutions[0], solutions[1], [numbers[i] for i in halves[0]], [numbers[i] for i in halves[1]])
