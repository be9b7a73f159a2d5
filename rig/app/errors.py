"""The one place that decides what a user's mistake is, and how it reads.

A user's mistake is an error of one of the packages' roots (rig's RigError, the drivers'
DeviceError, calib's CalibrationError, the fakes' WorldFileError) or an error the operating
system raised (an OSError with an errno: a missing file, a full disk, a busy port). It becomes
one line and a non-zero exit. Anything else, a ValueError or a KeyError from the code itself,
is a bug and keeps its traceback (python-can's ``error_check`` does the same for its backends)."""

from __future__ import annotations

import errno

from rig.errors import RigError


class Failure(RigError):
    """A command that ends short of what it was asked, in one line, with its exit code (130 for
    an interrupt, as a shell reports a process stopped by SIGINT)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def user_error_types() -> tuple[type[Exception], ...]:
    """The roots of what a user can get wrong. Imported when an error is being handled: a
    command that got this far has loaded them anyway."""
    from calib.errors import CalibrationError
    from drivers.errors import DeviceError
    from fakes.world import WorldFileError

    return (RigError, DeviceError, CalibrationError, WorldFileError)


def is_user_error(error: BaseException) -> bool:
    if isinstance(error, OSError):
        return error.errno is not None  # the operating system's own word, not the code's
    return isinstance(error, user_error_types())


def explain(error: BaseException) -> str:
    """An error in words a user can act on (a full disk says so, not only its errno)."""
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        where = f" writing {error.filename}" if error.filename else ""
        return f"the disk is full{where}; free some space, then run the command again (an acquisition resumes with --resume)"
    return str(error)


def exit_code(error: BaseException) -> int:
    return error.exit_code if isinstance(error, Failure) else 1
