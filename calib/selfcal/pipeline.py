"""From tracked points of translation groups to the linear and the refined intrinsics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from calib.selfcal.linear import LinearSolution, linear_intrinsics
from calib.selfcal.refine import LensChoice, RefinedSolution, TranslationGroup, fit_group_homographies, refine


@dataclass(frozen=True)
class TranslationCalibration:
    """Both estimates: ``linear`` (paper 000) and ``refined`` (bundle adjustment it seeds)."""

    linear: LinearSolution
    refined: RefinedSolution


def calibrate_translation_groups(
    groups: Sequence[TranslationGroup],
    image_size: tuple[float, float],
    image_center: tuple[float, float] | None = None,
    with_distortion: LensChoice = False,
    robust: bool = False,
) -> TranslationCalibration:
    """Homographies per moved frame, the linear solve on them, then the refinement.

    ``robust`` fits the homographies with MAGSAC (for matched features with outliers).
    Raises the errors of ``linear_intrinsics`` when the motion set is degenerate.
    """
    homographies = fit_group_homographies(groups, robust=robust)
    linear = linear_intrinsics(homographies, image_size=image_size, image_center=image_center)
    refined = refine(groups, seed=linear, with_distortion=with_distortion, homographies=homographies)
    return TranslationCalibration(linear=linear, refined=refined)
