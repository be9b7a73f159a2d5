"""Stage errors a caller can act on, one class per kind of failure.

Each also inherits the built-in exception it is (as python-can's do), so code that knows
nothing of stages still handles them: a ReplyTimeout is a TimeoutError, a lost connection a
ConnectionError, a target outside the soft limits a ValueError.
"""

from __future__ import annotations

from drivers.errors import DeviceError


class StageError(DeviceError):
    """Base class of everything a stage driver raises."""


class LimitViolation(StageError, ValueError):
    """A target is outside the soft limits; nothing was sent to the device."""


class NotHomedError(StageError):
    """The stage has no trusted position reference (home it first)."""


class DeviceAlarm(StageError):
    """The device reported an alarm or fault, with its own code and text."""

    def __init__(self, code: int | str, text: str, device: str = "") -> None:
        self.code = code
        self.text = text
        prefix = f"{device} " if device else ""
        super().__init__(f"{prefix}alarm {code}: {text}")


class CommandRejected(StageError):
    """The device refused a command (its error code and text)."""

    def __init__(self, code: int | str, text: str, command: str = "") -> None:
        self.code = code
        self.text = text
        self.command = command
        super().__init__(f"command {command!r} rejected with error {code}: {text}")


class MalformedReply(StageError, ValueError):
    """The device sent a reply that breaks its protocol (a status report with a missing or
    non-numeric coordinate, say): nothing it says can be trusted until it is read again."""


class ReplyTimeout(StageError, TimeoutError):
    """The device did not answer within the time allowed."""


class MoveTimeout(ReplyTimeout):
    """The device answers but a move did not finish in the time it should take (a stall, an
    obstruction, speeds slower than the config says); the stage was stopped."""


class Disconnected(StageError, ConnectionError):
    """The connection to the device was lost."""


class MotionIncomplete(StageError):
    """The device reported the move done but the read-back differs from the target."""


class PortInUse(Disconnected):
    """Another program holds the controller's port; nothing was sent."""
