"""Zaber ASCII protocol, free of I/O: command lines, reply parsing, flags and reasons.

Commands are ``/<device> <axis> <command> [data]`` terminated by a newline. Replies read
``@<device:02> <axis> <OK|RJ> <IDLE|BUSY> <flag> <data>``; ``!`` lines are alerts and ``#``
lines info, pushed by the device. The flag is ``--`` or the two-letter code of the most
important active fault (F..), warning (W..) or notice (N..).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from drivers.stage.errors import MalformedReply

FAULTS = {
    "FF": "critical system error",
    "FN": "peripheral not supported",
    "FZ": "peripheral inactive",
    "FH": "hardware emergency stop: driver disabled",
    "FV": "overvoltage or undervoltage: driver disabled",
    "FO": "driver disabled on startup or by command",
    "FC": "current inrush error",
    "FM": "motor temperature error",
    "FD": "driver disabled",
    "FQ": "encoder error",
    "FT": "excessive twist",
    "FI": "index error",
    "FA": "analog encoder sync error",
    "FS": "stalled and stopped",
    "FB": "stream bounds error",
    "FP": "interpolated path deviation",
    "FE": "limit error",
}
WARNINGS = {
    "WL": "unexpected limit trigger",
    "WV": "voltage out of range",
    "WT": "controller temperature high",
    "WS": "stalled with recovery",
    "WM": "displaced when stationary",
    "WR": "no reference position",
    "WH": "device not homed",
    "WP": "invalid calibration type",
}
NOT_HOMED_FLAGS = ("WR", "WH")
# Warnings that mean the last motion did not go as commanded.
MOTION_WARNINGS = ("WL", "WS", "WM")
REJECTION_REASONS = {
    "AGAIN": "the command could not be processed now: send it again",
    "BADAXIS": "the axis number is not valid for this device",
    "BADCOMMAND": "the command is not recognised",
    "BADDATA": "the data is out of range or malformed",
    "BADMESSAGEID": "the message id is not valid",
    "DEVICEONLY": "the command applies to the whole device only",
    "FULL": "the device's buffer is full",
    "LOCKSTEP": "the axis is part of a lockstep group",
    "NOACCESS": "the access level is too low",
    "PARKED": "the device is parked",
    "STATUSBUSY": "the device is busy",
}


def command(device: int, axis: int, text: str) -> bytes:
    return f"/{device} {axis} {text}\n".encode("ascii")


@dataclass(frozen=True)
class Reply:
    device: int
    axis: int
    accepted: bool
    busy: bool
    flag: str
    data: str

    def flag_text(self) -> str:
        return FAULTS.get(self.flag) or WARNINGS.get(self.flag) or self.flag

    def integer(self, what: str) -> int:
        """The reply's first data word as an integer (a position, say); MalformedReply when
        the reply carries none or something else."""
        words = self.data.split()
        if not words or not _INTEGER.match(words[0]):
            raise MalformedReply(f"Zaber device {self.device} axis {self.axis} replied {self.data!r} where {what} was expected")
        return int(words[0])


_INTEGER = re.compile(r"^-?[0-9]{1,12}$")  # ASCII digits only: int() also takes other scripts'
_REPLY = re.compile(r"^@(\d{2}) (\d+) (OK|RJ) (IDLE|BUSY) (--|[A-Z]{2}) ?(.*)$")


def parse_reply(line: str) -> Reply | None:
    """A ``@..`` reply, or None for alerts, info lines and anything malformed."""
    match = _REPLY.match(line.strip())
    if not match:
        return None
    device, axis, flag_ok, status, flag, data = match.groups()
    return Reply(int(device), int(axis), flag_ok == "OK", status == "BUSY", flag, data.strip())


@dataclass(frozen=True)
class Alert:
    """A pushed ``!<device:02> <axis> <IDLE|BUSY> <flag> [data]`` alert (``comm.alert 1``)."""

    device: int
    axis: int
    busy: bool
    flag: str
    data: str


_ALERT = re.compile(r"^!(\d{2}) (\d+) (IDLE|BUSY) (--|[A-Z]{2}) ?(.*)$")


def parse_alert(line: str) -> Alert | None:
    match = _ALERT.match(line.strip())
    if not match:
        return None
    device, axis, status, flag, data = match.groups()
    return Alert(int(device), int(axis), status == "BUSY", flag, data.strip())
