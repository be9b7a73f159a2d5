"""The root of the errors rig raises for what a user can get wrong: a config, a plan, a
session, an export, the simulator. Each message names the problem and the fix.

The CLI turns these (with calib's CalibrationError, the drivers' DeviceError, the fakes'
WorldFileError and the operating system's own errors) into one line and a non-zero exit, in
one place (``rig.app.errors``); anything else is a bug and keeps its traceback."""

from __future__ import annotations


class RigError(Exception):
    """Base class of rig's errors a user can act on."""


class SimError(RigError):
    """A simulator that cannot be started, found or stopped, or cannot do what the config asks of it."""
