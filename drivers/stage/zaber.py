"""Zaber ASCII stage driver: one Zaber axis per stage axis, addressed as (device, axis).

Positions travel in microsteps; this driver converts with each axis's ``microstep_mm``.
Replies carry a flag: faults (F..) and motion warnings (WL, WS, WM) become DeviceAlarm with
the device's code and text, WR/WH mean not homed. Every move is ``move abs``, relative
moves included, so a retried command cannot move twice.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.stage import zaber_codec as codec
from drivers.stage.base import AxisLimits, StageBase, StageStatus, move_timeout_s, trapezoid_time_s, units_inside
from drivers.stage.errors import CommandRejected, DeviceAlarm, ReplyTimeout
from drivers.stage.lines import open_line_link


@dataclass(frozen=True)
class ZaberAxis:
    """How one stage axis maps onto a Zaber device: address, axis number, microstep size
    (mm), soft limits (mm), and the speed and acceleration used to bound waits."""

    name: str
    device: int
    axis: int
    microstep_mm: float
    minimum_mm: float
    maximum_mm: float
    speed_mm_s: float = 20.0
    acceleration_mm_s2: float = 200.0


class ZaberStage(StageBase):
    not_homed_detail = " (no reference position: WR/WH)"

    def __init__(
        self,
        url: str,
        axes: Sequence[ZaberAxis],
        settle_s: float = 0.05,
        tolerance_mm: float = 0.002,
        reply_timeout_s: float = 1.0,
        poll_interval_s: float = 0.01,
        baudrate: int = 115200,
        alerts: bool = False,
    ) -> None:
        self.device = "Zaber"
        self.zaber_axes = list(axes)
        self.axes = tuple(a.name for a in self.zaber_axes)
        self.limits = [AxisLimits(a.name, a.minimum_mm, a.maximum_mm) for a in self.zaber_axes]
        self.settle_s, self.tolerance_mm = settle_s, tolerance_mm
        self.reply_timeout_s, self.poll_interval_s = reply_timeout_s, poll_interval_s
        self._link = open_line_link(url, baudrate, reply_timeout_s, "Zaber")
        self._pending_alert: DeviceAlarm | None = None
        self.found_moving = self._stop_if_moving()
        self.warnings = [self.found_moving] if self.found_moving else []
        if alerts:
            # Devices then push "!" alerts when motion ends or a fault strikes; a fault seen in
            # one is raised by the next exchange, after its own reply has been read.
            for axis in self.zaber_axes:
                self._ask(axis, "set comm.alert 1", check_flags=False)

    def _stop_if_moving(self) -> str | None:
        """Stop a stage that is moving when this connection opens (a killed command's last
        move); what was found, in words, or None (at rest, or not answering yet)."""
        try:
            replies = [self._ask(axis, "get pos", check_flags=False) for axis in self.zaber_axes]
        except ReplyTimeout:
            return None
        if not any(r.busy for r in replies):
            return None
        where = [round(self._millimetres(r, a), 4) for r, a in zip(replies, self.zaber_axes, strict=True)]
        self.stop()
        return f"Zaber: the stage was moving (at {where} mm) when this command connected; it was stopped with a controlled deceleration"

    def _ask(self, axis: ZaberAxis, text: str, check_flags: bool = True) -> codec.Reply:
        """Send one command to one axis and return its reply (alerts and info skipped)."""
        self._link.write(codec.command(axis.device, axis.axis, text))
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            line = self._link.readline(deadline)
            alert = codec.parse_alert(line)
            if alert is not None and (alert.flag in codec.FAULTS or alert.flag in codec.MOTION_WARNINGS):
                flag_text = codec.FAULTS.get(alert.flag) or codec.WARNINGS.get(alert.flag, alert.flag)
                self._pending_alert = DeviceAlarm(alert.flag, flag_text, f"Zaber device {alert.device} axis {alert.axis}")
            reply = codec.parse_reply(line)
            if reply is None or reply.device != axis.device or reply.axis not in (axis.axis, 0):
                continue
            if check_flags and self._pending_alert is not None:
                alarm, self._pending_alert = self._pending_alert, None
                raise alarm
            if not reply.accepted:
                raise CommandRejected(reply.data, codec.REJECTION_REASONS.get(reply.data, "rejected"), text)
            if check_flags and (reply.flag in codec.FAULTS or reply.flag in codec.MOTION_WARNINGS):
                raise DeviceAlarm(reply.flag, reply.flag_text(), f"Zaber device {axis.device} axis {axis.axis}")
            return reply

    def _poll(self) -> list[codec.Reply]:
        return [self._ask(axis, "get pos") for axis in self.zaber_axes]

    @staticmethod
    def _millimetres(reply: codec.Reply, axis: ZaberAxis) -> float:
        return reply.integer("a position") * axis.microstep_mm

    def status(self) -> StageStatus:
        replies = [self._ask(axis, "get pos", check_flags=False) for axis in self.zaber_axes]
        flags = [r.flag for r in replies if r.flag != "--"]
        alarms = [f"{r.flag}: {r.flag_text()}" for r in replies if r.flag in codec.FAULTS or r.flag in codec.MOTION_WARNINGS]
        return StageStatus(
            state="BUSY" if any(r.busy for r in replies) else "IDLE",
            position_mm=np.array([self._millimetres(r, a) for r, a in zip(replies, self.zaber_axes, strict=True)]),
            idle=not any(r.busy for r in replies),
            homed=not any(f in codec.NOT_HOMED_FLAGS for f in flags),
            alarm="; ".join(alarms) or None,
        )

    def identity(self) -> str:
        """The serial number of every device in the chain (``get system.serial``)."""
        serials = {a.device: self._ask(a, "get system.serial", check_flags=False).data for a in self.zaber_axes}
        return "Zaber " + ", ".join(f"device {device} serial {serial}" for device, serial in sorted(serials.items()))

    def position(self) -> np.ndarray:
        return np.array([self._millimetres(r, a) for r, a in zip(self._poll(), self.zaber_axes, strict=True)])

    def home(self) -> None:
        for axis in self.zaber_axes:
            self._ask(axis, "home", check_flags=False)
        travel = max(a.maximum_mm - a.minimum_mm for a in self.zaber_axes)
        slowest = min(a.speed_mm_s for a in self.zaber_axes)
        self.wait_idle(move_timeout_s(trapezoid_time_s(travel, slowest, min(a.acceleration_mm_s2 for a in self.zaber_axes))))

    def clear_alarm(self) -> None:
        """``warnings clear`` on every device: the explicit acknowledgement of a fault."""
        for device in sorted({a.device for a in self.zaber_axes}):
            self._link.write(f"/{device} warnings clear\n".encode("ascii"))
            deadline = time.monotonic() + self.reply_timeout_s
            while (reply := codec.parse_reply(self._link.readline(deadline))) is None or reply.device != device:
                pass

    def _move_reference(self) -> tuple[bool, np.ndarray | None]:
        status = self.status()
        return status.homed, status.position_mm

    def _move_time_s(self, start_mm: np.ndarray, target_mm: np.ndarray) -> float:
        return max(
            trapezoid_time_s(t - s, a.speed_mm_s, a.acceleration_mm_s2)
            for t, s, a in zip(target_mm, start_mm, self.zaber_axes, strict=True)
        )

    def _send_target(self, target_mm: np.ndarray) -> None:
        for axis, target, limits in zip(self.zaber_axes, target_mm, self.limits, strict=True):
            self._ask(axis, f"move abs {units_inside(target, axis.microstep_mm, limits)}")

    def _at_rest(self) -> bool:
        return not any(r.busy for r in self._poll())

    def stop(self) -> None:
        """``stop`` on every axis (a controlled deceleration), then wait for rest."""
        for axis in self.zaber_axes:
            self._ask(axis, "stop", check_flags=False)
        fastest = max(a.speed_mm_s / a.acceleration_mm_s2 for a in self.zaber_axes)
        deadline = time.monotonic() + move_timeout_s(fastest, margin_s=0.5)
        while any(r.busy for r in (self._ask(a, "get pos", check_flags=False) for a in self.zaber_axes)):
            if time.monotonic() > deadline:
                raise ReplyTimeout("Zaber: the stage did not come to rest after stop")
            time.sleep(self.poll_interval_s)

    def close(self) -> None:
        self._link.close()
