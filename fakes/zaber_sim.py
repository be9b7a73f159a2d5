"""Zaber ASCII devices simulated on a pseudo-terminal (a daisy chain on one port).

Written from Zaber's ASCII protocol manual, not from the driver's codec. Each device has
one or more axes that move in microsteps with a trapezoidal profile between 0 and
``limit_max``; an axis reports WR (no reference position) until homed. Replies are
``@<device:02> <axis> <OK|RJ> <IDLE|BUSY> <flag> <data>`` with the most important active flag.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable

import numpy as np

from fakes.motion_profile import StraightMove
from fakes.pty_device import PtyDevice


class _Axis:
    def __init__(self, limit_max: int, speed: float, acceleration: float) -> None:
        self.position = 0.0
        self.limit_max = limit_max
        self.speed, self.acceleration = speed, acceleration
        self.homed = False
        self.homing = False  # the current move is a homing cycle
        self.move: StraightMove | None = None
        self.flags: set[str] = {"WR"}

    def current(self, now: float) -> float:
        return float(self.move.position(now)[0]) if self.move is not None else self.position


# Precedence of flags in a reply: faults, then warnings, then notices.
_PRECEDENCE = ("FZ", "FS", "FE", "WL", "WS", "WR", "WH", "NI")


class ZaberSimulator(PtyDevice):
    """``devices`` maps address -> number of axes. Speeds in microsteps/s. ``listener`` is
    called with every axis position (microsteps, ordered by device then axis) as they move,
    e.g. a ``fakes.world_link.WorldLink``."""

    def __init__(
        self,
        devices: dict[int, int] | None = None,
        limit_max: int = 2_000_000,
        speed: float = 400_000.0,
        acceleration: float = 4_000_000.0,
        listener: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        super().__init__()
        self.listener = listener
        self.axes = {
            (address, number): _Axis(limit_max, speed, acceleration)
            for address, count in (devices or {1: 1, 2: 1, 3: 1}).items()
            for number in range(1, count + 1)
        }
        self.lines: list[str] = []
        self.alerts = False
        self.serial_base = 40000  # device N answers serial 40000 + N
        self._line = bytearray()
        self._faults: dict[str, dict] = {}
        self._garbage = random.Random(1)

    def inject(self, fault: str, **options: float) -> None:
        """'no_reply', 'garbage', 'slow_replies' (delay_s), 'stall' (at), 'limit_hit' (at),
        'peripheral_inactive', 'disconnect_mid_move' (at), 'miss_target' (steps)."""
        if fault == "no_reply":
            self.mute = True
        elif fault == "slow_replies":
            self.reply_delay_s = options.get("delay_s", 0.5)
        elif fault in ("garbage", "stall", "limit_hit", "peripheral_inactive", "disconnect_mid_move", "miss_target"):
            self._faults[fault] = options
        else:
            raise ValueError(f"unknown Zaber fault {fault!r}")

    def at_rest(self) -> bool:
        now = time.monotonic()
        return all(axis.move is None or axis.move.finished(now) for axis in self.axes.values())

    def receive(self, data: bytes) -> None:
        for byte in data:
            if byte == ord("\n"):
                line = self._line.decode("ascii", errors="replace").strip()
                self._line.clear()
                self.lines.append(line)
                self._execute(line)
            elif byte != ord("\r"):
                self._line.append(byte)

    def _reply(self, address: int, axis: int, accepted: bool, busy: bool, flag: str, data: str) -> None:
        status = "BUSY" if busy else "IDLE"
        self.send(f"@{address:02d} {axis} {'OK' if accepted else 'RJ'} {status} {flag} {data}\r\n".encode("ascii"))

    def _flag(self, keys: list[tuple[int, int]]) -> str:
        active = set()
        for key in keys:
            active |= self.axes[key].flags
        if "peripheral_inactive" in self._faults:
            active.add("FZ")
        for flag in _PRECEDENCE:
            if flag in active:
                return flag
        return "--"

    def _execute(self, line: str) -> None:
        words = line.split()
        if not words or not words[0].startswith("/"):
            return
        try:
            address = int(words[0][1:]) if len(words[0]) > 1 else 0
            axis = int(words[1]) if len(words) > 1 and words[1].isdigit() else 0
        except ValueError:
            return
        rest = words[2:] if len(words) > 1 and words[1].isdigit() else words[1:]
        keys = [k for k in self.axes if k[0] == address and (axis == 0 or k[1] == axis)]
        if not keys:
            return  # no such device: real chains stay silent
        now = time.monotonic()
        busy = any(self.axes[k].move is not None for k in keys)
        text = " ".join(rest)
        if text == "get pos":
            data = " ".join(str(round(self.axes[k].current(now))) for k in keys)
            self._reply(address, axis, True, busy, self._flag(keys), data)
        elif text == "home":
            for key in keys:
                self._start(self.axes[key], 0.0, now, homing=True)
            self._reply(address, axis, True, True, self._flag(keys), "0")
        elif len(rest) == 3 and rest[0] == "move" and rest[1] in ("abs", "rel"):
            try:
                value = int(rest[2])
            except ValueError:
                self._reply(address, axis, False, busy, self._flag(keys), "BADDATA")
                return
            if axis == 0 and len(keys) > 1:
                self._reply(address, axis, False, busy, self._flag(keys), "BADAXIS")
                return
            target_axis = self.axes[keys[0]]
            target = value if rest[1] == "abs" else target_axis.current(now) + value
            if not 0 <= target <= target_axis.limit_max:
                self._reply(address, axis, False, busy, self._flag(keys), "BADDATA")
                return
            if not self._flag(keys).startswith("F"):  # a faulted axis does not move
                self._start(target_axis, float(target), now)
            self._reply(address, axis, True, True, self._flag(keys), "0")
        elif text in ("stop", "estop"):
            for key in keys:
                moving = self.axes[key]
                if moving.move is not None:
                    if text == "estop":
                        moving.position, moving.move = moving.current(now), None
                    else:
                        moving.move.hold_at = now
                    moving.flags.add("NI")
            self._reply(address, axis, True, busy, self._flag(keys), "0")
        elif text == "set comm.alert 1" or text == "set comm.alert 0":
            self.alerts = text.endswith("1")
            self._reply(address, axis, True, busy, self._flag(keys), "0")
        elif text == "warnings clear":
            flag = self._flag(keys)
            for key in keys:
                self.axes[key].flags -= {"WL", "WS", "FS", "FE", "NI"}
            self._reply(address, axis, True, busy, flag, "0")
        elif text == "get system.serial":
            self._reply(address, 0, True, busy, self._flag(keys), str(self.serial_base + address))
        elif text in ("get maxspeed", "get accel", "get limit.max"):
            first = self.axes[keys[0]]
            setting = {
                "get maxspeed": first.speed * 1.6384,
                "get accel": first.acceleration * 1.6384 / 10,
                "get limit.max": first.limit_max,
            }[text]
            self._reply(address, axis, True, busy, self._flag(keys), str(int(setting)))
        else:
            self._reply(address, axis, False, busy, self._flag(keys), "BADCOMMAND")

    def _start(self, axis: _Axis, target: float, now: float, homing: bool = False) -> None:
        if "miss_target" in self._faults and not homing:
            target += self._faults.pop("miss_target").get("steps", 100)
        axis.position = axis.current(now)
        axis.flags.discard("NI")
        axis.move = StraightMove(np.array([axis.position]), np.array([target]), axis.speed, axis.acceleration, now)
        axis.homing = homing

    def _notify(self, now: float) -> None:
        if self.listener is not None:
            self.listener(np.array([self.axes[key].current(now) for key in sorted(self.axes)]))

    def tick(self, now: float) -> None:
        if self.listener is not None and any(axis.move is not None for axis in self.axes.values()):
            self._notify(now)
        if "garbage" in self._faults:
            self.send(bytes(self._garbage.choice(b"@!#0123 OKRJIDLEBUSY-") for _ in range(16)))
        for axis in self.axes.values():
            move = axis.move
            if move is None:
                continue
            progress = move.travelled(now)[0] / move.length if move.length else 0.0
            for fault, flag in (("stall", "FS"), ("limit_hit", "WL")):
                if fault in self._faults and move.length and progress >= self._faults[fault].get("at", 0.5):
                    self._faults.pop(fault)
                    axis.position, axis.move = axis.current(now), None
                    axis.flags.add(flag)
                    self._alert(axis, flag)
                    return
            if "disconnect_mid_move" in self._faults and move.length and progress >= self._faults["disconnect_mid_move"].get("at", 0.5):
                self._faults.pop("disconnect_mid_move")
                self.disconnect()
                return
            if move.finished(now):
                axis.position, axis.move = float(move.position(now)[0]), None
                if getattr(axis, "homing", False):
                    axis.position, axis.homed = 0.0, True
                    axis.flags -= {"WR", "WH"}
                self._notify(now)
                self._alert(axis, self._flag([key for key, value in self.axes.items() if value is axis]))

    def _alert(self, axis: _Axis, flag: str) -> None:
        if self.alerts:
            address, number = next(key for key, value in self.axes.items() if value is axis)
            self.send(f"!{address:02d} {number} IDLE {flag}\r\n".encode("ascii"))
