"""GRBL 1.1 stage driver (G-code over serial, send-response streaming).

One command line at a time, each answered by ``ok`` or ``error:N`` before the next is sent
(the send-response protocol: a move is short enough that the character-counting protocol's
throughput buys nothing, and an error then always belongs to the line that caused it).
Moves are always absolute (``G90 G1`` in one block); relative moves become absolute targets
here, so a retried command cannot move twice. A move is done when GRBL reports Idle, the
read-back is within tolerance of the target and the settle time has passed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drivers.stage import grbl_codec as codec
from drivers.stage.base import AxisLimits, StageBase, StageStatus, move_timeout_s, straight_move_time_s, units_inside
from drivers.stage.errors import CommandRejected, DeviceAlarm, ReplyTimeout
from drivers.stage.lines import open_line_link

WELCOME_PREFIX = "Grbl "


# Alarms after which GRBL prints "[MSG:Reset to continue]" and answers nothing, not even a
# status query, until a soft reset: a hard limit (1).
CRITICAL_ALARMS = (1,)
# How long a feed hold may take to bring a controller found moving to rest (GRBL decelerates
# at its $12x accelerations; its settings cannot be read while it moves).
HOLD_TIMEOUT_S = 10.0


class GrblStage(StageBase):
    """A GRBL-controlled stage on ``url`` (a device path or any ``serial_for_url`` URL).

    ``limits`` default to GRBL's own travel from ``$$`` ([-$13x, 0] per axis, its machine
    coordinates after homing). ``feed_mm_min`` defaults to the slowest axis's max rate.

    Homed means a homing cycle (``$H``) finished in this controller session, never merely
    "not alarm-locked" (``$X`` unlocks without homing). GRBL reports no such flag, so the
    driver keeps it in ``homed_marker`` (a file, for the next connection) when given: written
    when ``$H`` answers ``ok``, removed by ``$X``, by an alarm that loses the position and by
    finding the controller in its alarm lock at connect (it boots into it with homing on).
    Without a marker, only a homing through this connection counts.
    """

    def __init__(
        self,
        url: str,
        axes: str = "XYZ",
        limits: Sequence[AxisLimits] | None = None,
        feed_mm_min: float | None = None,
        settle_s: float = 0.05,
        tolerance_mm: float = 0.005,
        reply_timeout_s: float = 2.0,
        poll_interval_s: float = 0.01,
        baudrate: int = 115200,
        homed_marker: Path | None = None,
    ) -> None:
        self.device = "GRBL"
        self.homed_marker = homed_marker
        self.axes = tuple(axes)
        self.settle_s = settle_s
        self.tolerance_mm = tolerance_mm
        self.reply_timeout_s = reply_timeout_s
        self.poll_interval_s = poll_interval_s
        self._link = open_line_link(url, baudrate, reply_timeout_s, "GRBL")
        self._alarm: DeviceAlarm | None = None
        self._critical: DeviceAlarm | None = None
        self._wco: np.ndarray | None = None
        # A controller found moving (a killed command's last move, another program's) is held
        # first: a soft reset while it moves would lose its position (alarm 3).
        self.found_moving = self._hold_if_moving()
        self._locked = self._reset()
        self.settings = self._read_settings()
        if self._locked:
            self._forget_homing()
            self._alarm = self._remembered_alarm()
        else:
            self._forget_alarm()  # unlocked since (by another program): the note is stale
        # Without homing configured ($22=0) there is no cycle to wait for: GRBL's position is
        # whatever it was switched on at, and moves are allowed as GRBL allows them.
        self.homed = not self.settings.homing or (not self._locked and self.homed_marker is not None and self.homed_marker.exists())
        if limits is None:
            limits = [AxisLimits(a, -float(t), 0.0) for a, t in zip(self.axes, self.settings.max_travel_mm, strict=True)]
        self.limits = list(limits)
        self.warnings = (
            ([self.found_moving] if self.found_moving else [])
            + ([f"GRBL is still locked by an earlier {self._alarm}"] if self._alarm else [])
            + self._limit_warnings()
        )
        self.feed_mm_min = float(feed_mm_min or np.min(self.settings.max_rate_mm_min))

    def _hold_if_moving(self) -> str | None:
        """Feed-hold a controller that is moving when this connection opens; what was found,
        in words, or None (idle, alarmed, or silent: booting, or in a critical alarm)."""
        try:
            report = self._query_status()
        except ReplyTimeout:
            return None
        moving = report.state in ("Run", "Jog", "Home") or (report.state == "Hold" and report.substate == 1)
        if not moving:
            return None
        where = np.round(report.machine_mm, 3).tolist() if report.machine_mm is not None else "an unknown position"
        self._link.write(codec.FEED_HOLD)
        deadline = time.monotonic() + HOLD_TIMEOUT_S
        while time.monotonic() < deadline:
            held = self._query_status()
            if held.state in ("Idle", "Alarm") or (held.state == "Hold" and held.substate == 0):
                break
            time.sleep(self.poll_interval_s)
        return f"GRBL was moving ({report.state} at {where} mm) when this command connected; it was held with a feed hold, then reset"

    def _limit_warnings(self) -> list[str]:
        """Where the configured soft limits allow more travel than the controller's own
        ($130-$132 over [-travel, 0], its machine space after homing), or GRBL checks none ($20=0)."""
        warnings = []
        for limit, travel in zip(self.limits, self.settings.max_travel_mm, strict=False):
            if limit.minimum_mm < -float(travel) or limit.maximum_mm > 0.0:
                warnings.append(
                    f"GRBL: the config lets {limit.name} travel over [{limit.minimum_mm:g}, {limit.maximum_mm:g}] mm, beyond the"
                    f" controller's own [{-float(travel):g}, 0] mm ($13x): check the config's limits against the machine"
                )
        if not self.settings.soft_limits:
            warnings.append("GRBL: its own soft limits are off ($20=0); only the config's limits guard the travel")
        return warnings

    # -- protocol plumbing ------------------------------------------------------------

    def _reset(self) -> bool:
        """Soft reset and wait for the welcome; True when GRBL comes up alarm-locked
        (homing required before motion)."""
        self._link.write(codec.SOFT_RESET)
        deadline = time.monotonic() + self.reply_timeout_s
        heard: list[str] = []
        try:
            while not (line := self._link.readline(deadline)).startswith(WELCOME_PREFIX):
                heard.append(line)
        except ReplyTimeout:
            raise ReplyTimeout(self._no_welcome(heard)) from None
        # The unlock hint follows the welcome at once when GRBL boots into its alarm lock.
        status = self._query_status()
        return status.state == "Alarm"

    def _no_welcome(self, heard: list[str]) -> str:
        """Why a connection found no GRBL: what was expected, what came, the likely causes."""
        received = "".join(f"{line}\n" for line in heard).encode() + self._link.pending
        count = len(received) + self._link.discarded_bytes
        came = "nothing came back" if count == 0 else f"{count} bytes came back ({received[:60]!r}{'...' if count > 60 else ''})"
        return (
            f"{self._link.device}: no GRBL welcome (a line starting {WELCOME_PREFIX!r}) within {self.reply_timeout_s:g} s of a"
            f" soft reset at {self._link.baudrate} baud, and {came}; likely the wrong port (another device answers there,"
            " or none: see ls /dev/serial/by-id), a baud rate the controller does not use ([stage] baud_rate), or a"
            " controller that is not GRBL"
        )

    def _record_alarm(self, line: str) -> DeviceAlarm | None:
        """Remember a pushed ``ALARM:N`` (it may arrive while waiting for anything else)."""
        code = codec.parse_code(line, "ALARM")
        if code is None:
            return None
        text = codec.alarm_text(code)
        if code in (1, 3, 6, 7, 8, 9):  # the position is lost
            self._forget_homing()
            text += " The machine position is lost: check the axis, clear the alarm, then home."
        self._alarm = DeviceAlarm(code, text, "GRBL")
        self._remember_alarm(code, text)
        if code in CRITICAL_ALARMS:
            self._critical = self._alarm
        return self._alarm

    @property
    def _alarm_marker(self) -> Path | None:
        return self.homed_marker.with_suffix(".alarm") if self.homed_marker is not None else None

    def _remember_alarm(self, code: int, text: str) -> None:
        """Keep an alarm's cause beside the homed marker: the reset every connection begins
        with keeps GRBL's lock but erases why it was locked."""
        if self._alarm_marker is not None:
            self._alarm_marker.parent.mkdir(parents=True, exist_ok=True)
            self._alarm_marker.write_text(json.dumps({"code": code, "text": text, "at": time.strftime("%Y-%m-%dT%H:%M:%S")}))

    def _remembered_alarm(self) -> DeviceAlarm | None:
        """The alarm an earlier connection saw, when GRBL is still locked by it."""
        if self._alarm_marker is None or not self._alarm_marker.exists():
            return None
        try:
            saved = json.loads(self._alarm_marker.read_text())
            return DeviceAlarm(int(saved["code"]), f"{saved['text']} (raised at {saved['at']}, before this command)", "GRBL")
        except (ValueError, KeyError, TypeError, OSError):
            return None  # a damaged note of an old alarm: GRBL's own lock still stands

    def _forget_alarm(self) -> None:
        self._alarm = None
        if self._alarm_marker is not None:
            self._alarm_marker.unlink(missing_ok=True)

    def _forget_homing(self) -> None:
        self.homed = False
        if self.homed_marker is not None:
            self.homed_marker.unlink(missing_ok=True)

    def _command(self, line: bytes, timeout_s: float | None = None) -> list[str]:
        """Send one line and return the lines received before its ``ok``."""
        self._link.write(line)
        deadline = time.monotonic() + (timeout_s or self.reply_timeout_s)
        received: list[str] = []
        text = line.decode().strip()
        while True:
            reply = self._link.readline(deadline)
            if reply == "ok":
                return received
            code = codec.parse_code(reply, "error")
            if code is not None:
                raise CommandRejected(code, codec.error_text(code), text)
            alarm = self._record_alarm(reply)
            if alarm is not None:
                raise alarm
            if reply:
                received.append(reply)

    def pulse_output(self, output: str) -> None:
        """Pulse a coolant output wired to a camera's trigger line: ``M8`` (flood) or ``M7``
        (mist) on, then ``M9`` off. GRBL switches it once the motion before it is done and
        answers then, so the frame it triggers is exposed with the stage at rest."""
        if output not in ("M7", "M8"):
            raise ValueError(f"a trigger output is M7 (mist) or M8 (flood), not {output!r}")
        self._command(f"{output}\n".encode())
        self._command(b"M9\n")

    def _query_status(self) -> codec.StatusReport:
        if self._critical is not None:
            raise self._critical  # GRBL answers nothing after a critical alarm until it is reset
        self._link.write(codec.STATUS_QUERY)
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            line = self._link.readline(deadline)
            report = codec.parse_status(line, self._wco)
            if report is not None:
                if report.wco_mm is not None:
                    self._wco = report.wco_mm
                return report
            if self._record_alarm(line) is not None and self._critical is not None:
                raise self._critical

    def _read_settings(self) -> codec.GrblSettings:
        values = dict(filter(None, (codec.parse_setting(line) for line in self._command(b"$$\n"))))
        return codec.GrblSettings.from_values(values, len(self.axes))

    # -- the Stage interface ----------------------------------------------------------

    def status(self) -> StageStatus:
        report = self._query_status()
        if report.machine_mm is None:
            raise ReplyTimeout("GRBL: status report without a position (is $10 set to report MPos or WPos?)")
        return StageStatus(
            state=report.state if report.substate is None else f"{report.state}:{report.substate}",
            position_mm=report.machine_mm[: len(self.axes)],
            idle=report.state == "Idle",
            homed=self.homed,
            alarm=(str(self._alarm) if self._alarm else "alarm lock: home the stage or clear the alarm")
            if report.state == "Alarm"
            else None,
        )

    def position(self) -> np.ndarray:
        return self.status().position_mm

    def identity(self) -> str:
        """GRBL's version and build info (``$I``; ``$I=name`` stores a machine's name there):
        GRBL has no serial number, so this is what tells one controller from another."""
        lines = [line for line in self._command(b"$I\n") if line.startswith("[VER:")]
        return f"GRBL {lines[0][1:-1]}" if lines else "GRBL (no version reported)"

    def home(self) -> None:
        """``$H``; its ``ok`` arrives when the cycle ends. A failed homing raises the alarm
        and stays locked: unlocking is the caller's explicit ``clear_alarm()``."""
        if not self.settings.homing:
            raise CommandRejected(5, codec.error_text(5), "$H")
        search_s = 1.5 * float(np.max(self.settings.max_travel_mm)) / (self.settings.homing_seek_mm_min / 60.0)
        self._command(b"$H\n", timeout_s=move_timeout_s(2.0 * search_s, margin_s=2.0))
        self.homed = True
        self._forget_alarm()
        if self.homed_marker is not None:
            self.homed_marker.parent.mkdir(parents=True, exist_ok=True)
            self.homed_marker.write_text(f"homed at {time.strftime('%Y-%m-%dT%H:%M:%S')}\n")

    def clear_alarm(self) -> None:
        """``$X``: the explicit unlock, for a user who has checked the machine. It leaves the
        stage not homed: the position it reports is not trusted until ``$H``."""
        self._command(b"$X\n")
        self._forget_alarm()
        if self.settings.homing:
            self._forget_homing()

    def _move_reference(self) -> tuple[bool, np.ndarray | None]:
        return (True, self.position()) if self.homed else (False, None)

    def _move_time_s(self, start_mm: np.ndarray, target_mm: np.ndarray) -> float:
        return straight_move_time_s(
            start_mm, target_mm, self.settings.max_rate_mm_min / 60.0, self.settings.acceleration_mm_s2, self.feed_mm_min / 60.0
        )

    def _send_target(self, target_mm: np.ndarray) -> None:
        words = [
            units_inside(t, codec.WORD_RESOLUTION_MM, limits) * codec.WORD_RESOLUTION_MM
            for t, limits in zip(target_mm, self.limits, strict=True)
        ]
        self._command(codec.move_line(words, "".join(self.axes), self.feed_mm_min))

    def _at_rest(self) -> bool:
        report = self._query_status()
        if report.state == "Alarm":
            raise self._alarm or DeviceAlarm("lock", "GRBL entered its alarm state", "GRBL")
        return report.state == "Idle"

    def stop(self) -> None:
        """Feed hold (a controlled deceleration that keeps the position), then a soft reset
        to flush the queued motion; resetting only once halted keeps GRBL out of alarm 3."""
        if self._critical is not None:
            # GRBL halted on its own and answers nothing until reset; the reset leaves its
            # alarm lock on (and the alarm recorded), for the user to clear after checking.
            self._critical = None
            self._locked = self._reset()
            return
        self._link.write(codec.FEED_HOLD)
        fastest = float(np.max(self.settings.max_rate_mm_min)) / 60.0
        deadline = time.monotonic() + move_timeout_s(fastest / float(np.min(self.settings.acceleration_mm_s2)), margin_s=0.5)
        while True:
            report = self._query_status()
            if report.state in ("Idle", "Alarm") or (report.state == "Hold" and report.substate == 0):
                break
            if time.monotonic() > deadline:
                break
            time.sleep(self.poll_interval_s)
        self._locked = self._reset()
        if self._locked:
            self._forget_homing()

    def close(self) -> None:
        self._link.close()
