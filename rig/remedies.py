"""What to do about a failure, in words, for the reason a failed session records."""

from __future__ import annotations

import errno

from drivers import stage
from drivers.camera import CameraError

RESUME = "then resume with --resume"

# The first class an error is an instance of decides; subclasses come before their bases.
_REMEDIES: list[tuple[type[BaseException], str]] = [
    (stage.PortInUse, "close the other program that holds the controller's port"),
    (stage.Disconnected, "check the cable and the controller's power, and that 'rig stage position' answers"),
    (stage.MoveTimeout, "check the axis for a stall or an obstruction, and the config's speeds against the controller's"),
    (
        stage.ReplyTimeout,
        "check the cable, the controller's power and the config's port (and baud rate), and that 'rig stage position' answers",
    ),
    (stage.DeviceAlarm, "check the stage for what raised the alarm, clear it with 'rig stage unlock' and home with 'rig stage home'"),
    (stage.MalformedReply, "check the cable, its shielding and the baud rate (a corrupted reply arrived)"),
    (stage.MotionIncomplete, "check the axis for a stall, an obstruction or a slipping coupling (and [stage] tolerance_mm)"),
    (stage.NotHomedError, "home the stage with 'rig stage home'"),
    (stage.LimitViolation, "check the plan against the config's soft limits"),
    (stage.CommandRejected, "check that the controller's settings match the config"),
    (CameraError, "check the camera's cable and power, and that no other program holds it"),
]


def remedy(error: BaseException, then: str = RESUME) -> str:
    """One clause saying how to go on after ``error``, ending with ``then`` (how to resume)."""
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        return f"free space on the disk, {then}"
    for kind, advice in _REMEDIES:
        if isinstance(error, kind):
            return f"{advice}, {then}"
    return f"fix the cause, {then}"


def failure_reason(error: BaseException, stopped: str, then: str = RESUME) -> str:
    """What a failed session records: the error, what became of the stage, what to do."""
    said = f"{type(error).__name__}: {error}"
    if not said.endswith(stopped):  # a driver that stopped the stage itself has said so
        said = f"{said}; {stopped}"
    return f"{said}; to go on: {remedy(error, then)}"
