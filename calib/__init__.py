"""The calibration core: pure math on points and images, no I/O, no hardware.

Two methods: ``calib.selfcal`` (paper 000, the intrinsics from orthogonal stage
translations) and ``calib.wand`` (paper 002, a camera pair from a moving wand); the geometry
they share is ``calib.geometry``, the camera and its lens model ``calib.camera``.
"""

import importlib
from typing import TYPE_CHECKING, Any

from calib.camera import PARAMETER_NAMES, CameraModel, Intrinsics, camera_matrix
from calib.errors import CalibrationError, DegenerateMotionError, NotPositiveDefiniteError, SingularConfigurationError
from calib.methods import SelfcalMethod, WandMethod

if TYPE_CHECKING:
    from calib.selfcal.linear import LinearSolution, linear_intrinsics, sigma_from_eigenvalues, sigma_from_minors
    from calib.selfcal.observability import Observability, observability
    from calib.selfcal.pipeline import TranslationCalibration, calibrate_translation_groups
    from calib.selfcal.refine import RefinedSolution
    from calib.selfcal.sequence import CapturedFrame, SequenceCalibration, calibrate_sequence
    from calib.wand.calibration import WandCalibration
    from calib.wand.calibration import calibrate as calibrate_wand

# The solvers need scipy (its linear algebra and optimisation: 0.6 s to import, 17 MiB of
# scipy.optimize resident), which what only reads or writes a camera (``rig export``, the
# records) never uses: each is imported on first use. (name: (module, its name there))
_SOLVERS = {
    "LinearSolution": ("calib.selfcal.linear", "LinearSolution"),
    "linear_intrinsics": ("calib.selfcal.linear", "linear_intrinsics"),
    "sigma_from_eigenvalues": ("calib.selfcal.linear", "sigma_from_eigenvalues"),
    "sigma_from_minors": ("calib.selfcal.linear", "sigma_from_minors"),
    "Observability": ("calib.selfcal.observability", "Observability"),
    "observability": ("calib.selfcal.observability", "observability"),
    "TranslationCalibration": ("calib.selfcal.pipeline", "TranslationCalibration"),
    "calibrate_translation_groups": ("calib.selfcal.pipeline", "calibrate_translation_groups"),
    "RefinedSolution": ("calib.selfcal.refine", "RefinedSolution"),
    "CapturedFrame": ("calib.selfcal.sequence", "CapturedFrame"),
    "SequenceCalibration": ("calib.selfcal.sequence", "SequenceCalibration"),
    "calibrate_sequence": ("calib.selfcal.sequence", "calibrate_sequence"),
    "WandCalibration": ("calib.wand.calibration", "WandCalibration"),
    "calibrate_wand": ("calib.wand.calibration", "calibrate"),
}


def __getattr__(name: str) -> Any:
    if name in _SOLVERS:
        module, attribute = _SOLVERS[name]
        return getattr(importlib.import_module(module), attribute)
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


__all__ = [
    "PARAMETER_NAMES",
    "CalibrationError",
    "CameraModel",
    "CapturedFrame",
    "DegenerateMotionError",
    "Intrinsics",
    "LinearSolution",
    "NotPositiveDefiniteError",
    "Observability",
    "RefinedSolution",
    "SelfcalMethod",
    "SequenceCalibration",
    "SingularConfigurationError",
    "TranslationCalibration",
    "WandCalibration",
    "WandMethod",
    "calibrate_sequence",
    "calibrate_translation_groups",
    "calibrate_wand",
    "camera_matrix",
    "linear_intrinsics",
    "observability",
    "sigma_from_eigenvalues",
    "sigma_from_minors",
]
