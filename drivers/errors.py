"""The root of every error a device driver raises for a device or a request a user can fix."""

from __future__ import annotations


class DeviceError(Exception):
    """Base class of StageError and CameraError: the device, its link or the request to it is
    at fault, and the message says what to do. A driver bug raises something else."""
