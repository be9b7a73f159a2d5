"""GRBL 1.1 wire format, free of I/O: lines to send, lines received, code tables.

From gnea/grbl doc/markdown/interface.md and commands.md: a command line is answered by
``ok`` or ``error:N``; ``ALARM:N``, ``[MSG:...]``, ``$N=value`` and ``<...>`` status reports
are pushed; ``?``, ``!``, ``~`` and 0x18 are single-byte real-time commands that never enter
the line buffer.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.stage.errors import MalformedReply

STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"

ERROR_CODES = {
    1: "G-code words consist of a letter and a value. Letter was not found.",
    2: "Numeric value format is not valid or missing an expected value.",
    3: "Grbl '$' system command was not recognized or supported.",
    4: "Negative value received for an expected positive value.",
    5: "Homing cycle is not enabled via settings.",
    6: "Minimum step pulse time must be greater than 3usec.",
    7: "EEPROM read failed. Reset and restored to default values.",
    8: "Grbl '$' command cannot be used unless Grbl is IDLE.",
    9: "G-code locked out during alarm or jog state.",
    10: "Soft limits cannot be enabled without homing also enabled.",
    11: "Max characters per line exceeded. Line was not processed and executed.",
    12: "Grbl '$' setting value exceeds the maximum step rate supported.",
    13: "Safety door detected as opened and door state initiated.",
    14: "Build info or startup line exceeded EEPROM line length limit.",
    15: "Jog target exceeds machine travel. Command ignored.",
    16: "Jog command with no '=' or contains prohibited g-code.",
    17: "Laser mode disabled. Requires PWM output.",
    20: "Unsupported or invalid g-code command found in block.",
    21: "More than one g-code command from same modal group found in block.",
    22: "Feed rate has not yet been set or is undefined.",
    23: "G-code command in block requires an integer value.",
    24: "Two G-code commands that both require the use of the XYZ axis words were detected in the block.",
    25: "A G-code word was repeated in the block.",
    26: "A G-code command implicitly or explicitly requires XYZ axis words in the block, but none were detected.",
    27: "N line number value is not within the valid range of 1 - 9,999,999.",
    28: "A G-code command was sent, but is missing some required P or L value words in the line.",
    29: "Grbl supports six work coordinate systems G54-G59. G59.1, G59.2, and G59.3 are not supported.",
    30: "The G53 G-code command requires either a G0 seek or G1 feed motion mode to be active.",
    31: "There are unused axis words in the block and G80 motion mode cancel is active.",
    32: "A G2 or G3 arc was commanded but there are no XYZ axis words in the selected plane.",
    33: "The motion command has an invalid target.",
    34: "A G2 or G3 arc, traced with the radius definition, had a mathematical error.",
    35: "A G2 or G3 arc, traced with the offset definition, is missing the IJK offset word.",
    36: "There are unused, leftover G-code words that aren't used by any command in the block.",
    37: "The G43.1 dynamic tool length offset command cannot apply an offset to an axis other than its configured axis.",
    38: "Tool number greater than max supported value.",
}

ALARM_CODES = {
    1: "Hard limit triggered. Machine position is likely lost due to sudden and immediate halt. Re-homing is highly recommended.",
    2: "G-code motion target exceeds machine travel. Machine position safely retained. Alarm may be unlocked.",
    3: "Reset while in motion. Grbl cannot guarantee position. Lost steps are likely. Re-homing is highly recommended.",
    4: "Probe fail. The probe is not in the expected initial state before starting probe cycle.",
    5: "Probe fail. Probe did not contact the workpiece within the programmed travel.",
    6: "Homing fail. Reset during active homing cycle.",
    7: "Homing fail. Safety door was opened during active homing cycle.",
    8: "Homing fail. Cycle failed to clear limit switch when pulling off. Try increasing pull-off setting or check wiring.",
    9: "Homing fail. Could not find limit switch within search distance.",
}


def error_text(code: int) -> str:
    return ERROR_CODES.get(code, "unknown error code")


def alarm_text(code: int) -> str:
    return ALARM_CODES.get(code, "unknown alarm code")


# A coordinate word carries four decimals (GRBL parses more, but reports three).
WORD_RESOLUTION_MM = 1e-4


def move_line(target_mm: Sequence[float] | np.ndarray, axes: str, feed_mm_min: float) -> bytes:
    """An absolute linear move: ``G90 G1 X.. Y.. Z.. F..`` (G90 in the same block, so a
    resent or misordered modal state can never turn it into a relative move)."""
    words = " ".join(f"{axis}{value:.4f}" for axis, value in zip(axes, target_mm, strict=True))
    return f"G90 G1 {words} F{feed_mm_min:.1f}\n".encode("ascii")


@dataclass(frozen=True)
class StatusReport:
    """A parsed ``<...>`` report; ``machine_mm`` is MPos (from WPos + WCO when the report
    gives work coordinates); ``wco_mm`` is None when the report carried no WCO field."""

    state: str
    substate: int | None
    machine_mm: np.ndarray | None
    work_mm: np.ndarray | None
    wco_mm: np.ndarray | None
    fields: dict[str, str]


_STATUS = re.compile(r"^<([^<>]*)>$")
MACHINE_STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep")


# A number as GRBL prints one: ASCII digits only (Python's float() also takes other scripts'
# digits, "inf" and "nan"), and not absurdly long.
_NUMBER = re.compile(r"^[-+]?(?:[0-9]{1,9}(?:\.[0-9]{0,6})?|\.[0-9]{1,6})$")
COORDINATES = 3  # GRBL 1.1 reports X, Y and Z (N_AXIS = 3), whatever the axes in use


def _number(text: str, what: str) -> float:
    if not _NUMBER.match(text):
        raise MalformedReply(f"GRBL sent {what} {text!r}, which is not a number as GRBL writes them")
    return float(text)


def _vector(text: str, field: str) -> np.ndarray:
    values = text.split(",")
    if len(values) != COORDINATES:
        raise MalformedReply(f"GRBL status field {field}:{text} has {len(values)} coordinates, not {COORDINATES}")
    return np.array([_number(v, f"a {field} coordinate") for v in values])


def parse_status(line: str, last_wco_mm: np.ndarray | None = None) -> StatusReport | None:
    """Parse a GRBL 1.1 status report (``<Idle|MPos:0.000,0.000,0.000|FS:0,0>``); None when
    the line is not one, MalformedReply when it is one with a broken position (a coordinate
    missing or not a number). ``last_wco_mm`` converts WPos reports that omit the WCO field
    (GRBL sends WCO only every 10-30 reports)."""
    match = _STATUS.match(line.strip())
    if not match:
        return None
    parts = match.group(1).split("|")
    state, _, sub = parts[0].partition(":")
    if state not in MACHINE_STATES:
        return None
    fields = {}
    for part in parts[1:]:
        key, _, value = part.partition(":")
        fields[key] = value
    wco = _vector(fields["WCO"], "WCO") if "WCO" in fields else None
    machine = _vector(fields["MPos"], "MPos") if "MPos" in fields else None
    work = _vector(fields["WPos"], "WPos") if "WPos" in fields else None
    offset = wco if wco is not None else last_wco_mm
    if machine is None and work is not None and offset is not None:
        machine = work + offset
    if work is None and machine is not None and offset is not None:
        work = machine - offset
    return StatusReport(state, int(sub) if sub.isascii() and sub.isdigit() else None, machine, work, wco, fields)


_SETTING = re.compile(r"^\$([0-9]{1,3})=(\S+)$")


def parse_setting(line: str) -> tuple[int, float] | None:
    """``$130=200.000`` -> (130, 200.0); None for other lines; MalformedReply for a setting
    whose value is not a number."""
    match = _SETTING.match(line.strip())
    return (int(match.group(1)), _number(match.group(2), f"setting ${match.group(1)} =")) if match else None


def parse_code(line: str, prefix: str) -> int | None:
    """The code of an ``error:N`` or ``ALARM:N`` line (``prefix`` 'error' or 'ALARM')."""
    line = line.strip()
    if line.startswith(prefix + ":"):
        value = line[len(prefix) + 1 :]
        return int(value) if value.isascii() and value.isdigit() and len(value) < 6 else None
    return None


@dataclass(frozen=True)
class GrblSettings:
    """What the driver reads from ``$$``: per-axis steps/mm, max rate (mm/min),
    acceleration (mm/s^2) and max travel (mm), and whether soft limits and homing are on."""

    steps_per_mm: np.ndarray
    max_rate_mm_min: np.ndarray
    acceleration_mm_s2: np.ndarray
    max_travel_mm: np.ndarray
    soft_limits: bool
    homing: bool
    homing_seek_mm_min: float
    raw: dict[int, float]

    @classmethod
    def from_values(cls, values: dict[int, float], axis_count: int = 3) -> GrblSettings:
        missing = [n for n in (100, 110, 120, 130) if n not in values]
        if missing:
            raise ValueError(f"GRBL settings lack {', '.join(f'${n}' for n in missing)}")

        def per_axis(base: int) -> np.ndarray:
            return np.array([values[base + i] for i in range(axis_count)])

        return cls(
            steps_per_mm=per_axis(100),
            max_rate_mm_min=per_axis(110),
            acceleration_mm_s2=per_axis(120),
            max_travel_mm=per_axis(130),
            soft_limits=bool(values.get(20, 0)),
            homing=bool(values.get(22, 0)),
            homing_seek_mm_min=float(values.get(25, 500.0)),
            raw=dict(values),
        )
