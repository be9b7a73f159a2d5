"""Errors the calibration core raises for inputs that cannot give an answer."""

from __future__ import annotations


class CalibrationError(Exception):
    """Base class: the data cannot be turned into camera parameters."""


class DegenerateMotionError(CalibrationError):
    """The translations do not constrain all five intrinsics (paper 000, Propositions 1-2).

    The message names what is wrong and how many more independent groups are needed;
    ``missing_groups`` carries that number for a planner to act on.
    """

    def __init__(self, message: str, missing_groups: int = 0) -> None:
        super().__init__(message)
        self.missing_groups = missing_groups


class NotPositiveDefiniteError(CalibrationError):
    """The estimated image of the absolute conic is not positive definite.

    This happens with too much noise for the motion set: the linear system was solvable but
    its solution is not the image of any real camera, so Cholesky cannot factor it.
    """


class SingularConfigurationError(CalibrationError):
    """The rig makes the equal-focal solution from F undefined (Sturm's singular case: the
    optical axes meet at a point equidistant from both cameras, or are parallel)."""


class IncomparableModelsError(CalibrationError, ValueError):
    """Two camera models that cannot be compared (different image sizes: not one camera's)."""


class SequenceError(CalibrationError, ValueError):
    """A captured sequence that is not one the self-calibration can use as it stands (no frames,
    a group without its base frame, frames of different sizes), with what is wrong."""
