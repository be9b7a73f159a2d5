"""Stage drivers: the Stage contract, the StageBase every driver extends, and the errors; drivers in ``grbl``, ``cia402``, ``zaber``."""

from drivers.stage.base import Approach, AxisLimits, Stage, StageBase, StageStatus
from drivers.stage.errors import (
    CommandRejected,
    DeviceAlarm,
    Disconnected,
    LimitViolation,
    MalformedReply,
    MotionIncomplete,
    MoveTimeout,
    NotHomedError,
    PortInUse,
    ReplyTimeout,
    StageError,
)

__all__ = [
    "Approach",
    "AxisLimits",
    "CommandRejected",
    "DeviceAlarm",
    "Disconnected",
    "LimitViolation",
    "MalformedReply",
    "MotionIncomplete",
    "MoveTimeout",
    "NotHomedError",
    "PortInUse",
    "ReplyTimeout",
    "Stage",
    "StageBase",
    "StageError",
    "StageStatus",
]
