"""The calibration core: pure math on points and images, no I/O, no hardware.

Two methods: ``calib.selfcal`` (paper 000, the intrinsics from orthogonal stage
translations) and ``calib.wand`` (paper 002, a camera pair from a moving wand); the geometry
they share is ``calib.geometry``, the camera and its lens model ``calib.camera``.
"""

from typing import TYPE_CHECKING, Any

from calib.camera import PARAMETER_NAMES, CameraModel, Intrinsics, camera_matrix
from calib.errors import CalibrationError, DegenerateMotionError, NotPositiveDefiniteError, SingularConfigurationError
from calib.methods import SelfcalMethod, WandMethod
from calib.selfcal.linear import LinearSolution, linear_intrinsics, sigma_from_eigenvalues, sigma_from_minors
from calib.selfcal.observability import Observability, observability
from calib.selfcal.pipeline import TranslationCalibration, calibrate_translation_groups
from calib.selfcal.refine import RefinedSolution
from calib.selfcal.sequence import CapturedFrame, SequenceCalibration, calibrate_sequence

if TYPE_CHECKING:
    from calib.wand.calibration import WandCalibration
    from calib.wand.calibration import calibrate as calibrate_wand


def __getattr__(name: str) -> Any:
    # The wand's solver needs scipy.optimize (17 MiB resident, 0.15 s to import), which a
    # self-calibration never uses: it is imported on first use.
    if name in ("WandCalibration", "calibrate_wand"):
        from calib.wand import calibration

        return calibration.WandCalibration if name == "WandCalibration" else calibration.calibrate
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
