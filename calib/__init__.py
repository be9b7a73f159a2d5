"""The calibration core: pure math on points and homographies, no I/O, no hardware."""

from calib.errors import CalibrationError, DegenerateMotionError, NotPositiveDefiniteError
from calib.intrinsics import PARAMETER_NAMES, Intrinsics, camera_matrix
from calib.observability import Observability, observability
from calib.pipeline import TranslationCalibration, calibrate_translation_groups
from calib.refine import RefinedSolution
from calib.selfcal import LinearSolution, linear_intrinsics, sigma_from_eigenvalues, sigma_from_minors

__all__ = [
    "PARAMETER_NAMES",
    "CalibrationError",
    "DegenerateMotionError",
    "Intrinsics",
    "LinearSolution",
    "NotPositiveDefiniteError",
    "Observability",
    "RefinedSolution",
    "TranslationCalibration",
    "calibrate_translation_groups",
    "camera_matrix",
    "linear_intrinsics",
    "observability",
    "sigma_from_eigenvalues",
    "sigma_from_minors",
]
