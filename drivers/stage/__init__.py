"""Stage drivers: the Stage protocol, its errors, and the GRBL, CiA 402 and Zaber drivers."""

from drivers.stage.base import AxisLimits, Stage, StageStatus
from drivers.stage.errors import (
    CommandRejected,
    DeviceAlarm,
    Disconnected,
    LimitViolation,
    MotionIncomplete,
    NotHomedError,
    ReplyTimeout,
    StageError,
)

__all__ = [
    "AxisLimits",
    "CommandRejected",
    "DeviceAlarm",
    "Disconnected",
    "LimitViolation",
    "MotionIncomplete",
    "NotHomedError",
    "ReplyTimeout",
    "Stage",
    "StageError",
    "StageStatus",
]
