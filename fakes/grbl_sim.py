"""A GRBL 1.1 controller simulated on a pseudo-terminal.

Written from GRBL's interface documentation (gnea/grbl doc/markdown: interface.md,
commands.md, settings), not from the driver's codec, so a misreading in one shows up as a
failure in the other. Three axes move together along straight lines with a trapezoidal
speed profile limited per axis ($110-$112, $120-$122); machine coordinates run from
-max travel ($130-$132) to 0, the home switches sitting at 0. Faults can be injected.
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable, Sequence

import numpy as np

from fakes.motion_profile import StraightMove
from fakes.pty_device import PtyDevice

WELCOME = b"\r\nGrbl 1.1h ['$' for help]\r\n"
_WORD = re.compile(r"([A-Z])([-+]?[0-9]*\.?[0-9]+)")


class GrblSimulator(PtyDevice):
    """GRBL on a pty. ``port`` is the tty path for the driver; ``instant`` makes every move
    and homing cycle take no time (for measuring host-side overhead); ``listener`` is called
    with the machine position (mm) whenever it changes. The coolant outputs (M7 mist, M8
    flood, M9 both off) switch once the motion queued before them is done, as GRBL's do, and
    each ``output_listeners`` callable is told of every change as (output, on)."""

    def __init__(
        self,
        max_travel_mm: Sequence[float] = (300.0, 300.0, 300.0),
        max_rate_mm_min: Sequence[float] = (6000.0, 6000.0, 6000.0),
        acceleration_mm_s2: Sequence[float] = (1000.0, 1000.0, 1000.0),
        homing: bool = True,
        soft_limits: bool = True,
        instant: bool = False,
        listener: Callable[[np.ndarray], None] | None = None,
        build_info: str = "",
    ) -> None:
        super().__init__()
        self.build_info = build_info  # what $I= stores in a real controller (a machine's name, say)
        self.settings = {
            0: 10,
            1: 25,
            10: 1,
            11: 0.010,
            12: 0.002,
            13: 0,
            20: int(soft_limits),
            21: 1,
            22: int(homing),
            23: 0,
            24: 25.0,
            25: 3000.0,
            26: 250,
            27: 1.0,
        }
        for i in range(3):
            self.settings[100 + i] = 250.0
            self.settings[110 + i] = float(max_rate_mm_min[i])
            self.settings[120 + i] = float(acceleration_mm_s2[i])
            self.settings[130 + i] = float(max_travel_mm[i])
        self.instant = instant
        self.listener = listener
        self.output_listeners: list[Callable[[str, bool], None]] = []
        self.motion_s = 0.0  # the physical time of every move it was asked to make (trapezoidal profiles)
        self.outputs = {"mist": False, "flood": False}
        self._pending_outputs: dict[str, bool] | None = None
        self.position = np.array([-10.0, -10.0, -10.0])
        self.state = "Alarm" if homing else "Idle"
        self.locked = homing
        self.homed = False
        self.absolute = True
        self.feed: float | None = None
        self.queue: list[np.ndarray] = []
        self.segment: StraightMove | None = None
        self.homing_until: float | None = None
        self.lines: list[str] = []
        self.critical = False  # a critical alarm: nothing is answered until a soft reset
        self.realtime: list[str] = []  # the realtime commands received (! ~ and soft reset), in order
        self._line = bytearray()
        self._faults: dict[str, dict] = {}
        self._garbage = random.Random(0)
        self.send(WELCOME)
        if homing:
            self.send(b"[MSG:'$H'|'$X' to unlock]\r\n")

    # -- fault injection ------------------------------------------------------------

    def inject(self, fault: str, **options: float) -> None:
        """'no_reply', 'garbage', 'slow_replies' (delay_s), 'alarm_mid_move' (code, at),
        'disconnect_mid_move' (at), 'homing_fail' (code), 'miss_target' (offset_mm: the next
        move ends that far off, as with lost steps), 'stall' (the next move never ends),
        'lost_coordinate' (one status report during the next move lacks its last coordinate).
        ``at`` is the fraction of the next move after which the fault strikes."""
        if fault == "no_reply":
            self.mute = True
        elif fault == "slow_replies":
            self.reply_delay_s = options.get("delay_s", 0.5)
        elif fault in ("garbage", "alarm_mid_move", "disconnect_mid_move", "homing_fail", "miss_target", "stall", "lost_coordinate"):
            self._faults[fault] = options
        else:
            raise ValueError(f"unknown GRBL fault {fault!r}")

    def at_rest(self) -> bool:
        return self.segment is None or self.segment.finished(self._now())

    # -- byte handling --------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        for byte in data:
            char = bytes([byte])
            if self.critical and char != b"\x18":
                continue  # after "Reset to continue" GRBL answers nothing, not even '?', until a soft reset
            if char == b"?":
                self._report_status()
            elif char == b"!":
                self.realtime.append("feed hold")
                self._feed_hold()
            elif char == b"~":
                self.realtime.append("cycle start")
                self._cycle_start()
            elif char == b"\x18":
                self.realtime.append("soft reset")
                self._soft_reset()
            elif char == b"\n":
                line = self._line.decode("ascii", errors="replace").strip().upper()
                self._line.clear()
                self.lines.append(line)
                self._execute(line)
            elif char != b"\r":
                self._line += char

    def _reply(self, text: str) -> None:
        self.send(text.encode("ascii") + b"\r\n")

    def _now(self) -> float:
        import time

        return time.monotonic()

    def _report_status(self) -> None:
        position = self._current_position(self._now())
        state = self.state
        if state == "Hold":
            state = f"Hold:{0 if self.segment is None or self.segment.finished(self._now()) else 1}"
        coordinates = ",".join(f"{v:.3f}" for v in position)
        if "lost_coordinate" in self._faults and self.segment is not None:
            self._faults.pop("lost_coordinate")
            coordinates = coordinates.rpartition(",")[0]  # one report with Z gone, as a noisy link can deliver
        self._reply(f"<{state}|MPos:{coordinates}|FS:{int(self.feed or 0)},0>")

    def _current_position(self, now: float) -> np.ndarray:
        return self.segment.position(now) if self.segment is not None else self.position

    def _feed_hold(self) -> None:
        if self.state == "Run" and self.segment is not None:
            self.segment.hold_at = self._now()
            self.state = "Hold"

    def _cycle_start(self) -> None:
        if self.state == "Hold" and self.segment is not None and self.segment.finished(self._now()):
            target = self.segment.end
            self.position = self.segment.position(self._now())
            self.segment = None
            self.queue.insert(0, target)
            self.state = "Idle"

    def _soft_reset(self) -> None:
        now = self._now()
        moving = self.state in ("Run", "Home") or (self.state == "Hold" and self.segment is not None and not self.segment.finished(now))
        if self.segment is not None:
            self.position = self.segment.position(now)
        self.segment, self.queue, self.homing_until = None, [], None
        self._pending_outputs = None
        self._line.clear()
        self.critical = False
        self.send(WELCOME)
        if moving:
            self._alarm(3, reset_message=False)
            self.send(b"[MSG:'$H'|'$X' to unlock]\r\n")
        elif self.locked:
            self.state = "Alarm"
            self.send(b"[MSG:'$H'|'$X' to unlock]\r\n")
        else:
            self.state = "Idle"

    def _alarm(self, code: int, reset_message: bool = True) -> None:
        self.state = "Alarm"
        self.locked = True
        if code in (1, 3, 6, 7, 8, 9):
            self.homed = False
        self._reply(f"ALARM:{code}")
        if reset_message:
            self._reply("[MSG:Reset to continue]")
        if code == 1:
            # A hard limit is GRBL's critical event: motion halts at once and nothing is answered
            # until a soft reset. Other alarms (a failed homing, say) leave it answering.
            self.critical = True
            self.segment, self.queue = None, []

    # -- line commands ----------------------------------------------------------------

    def _execute(self, line: str) -> None:
        if line == "":
            self._reply("ok")
        elif line.startswith("$"):
            self._system_command(line)
        else:
            self._gcode(line)

    def _system_command(self, line: str) -> None:
        if line == "$$":
            for key in sorted(self.settings):
                value = self.settings[key]
                self._reply(f"${key}={value:.3f}" if isinstance(value, float) else f"${key}={value}")
            self._reply("ok")
        elif line == "$H":
            if not self.settings[22]:
                self._reply("error:5")
                return
            if "homing_fail" in self._faults:
                self._alarm(self._faults.pop("homing_fail").get("code", 9))
                return
            seek = self.settings[25] / 60.0
            self.state = "Home"
            self.homing_until = self._now() + (0.0 if self.instant else float(np.max(np.abs(self.position))) / seek + 0.05)
        elif line == "$X":
            if self.state == "Alarm":
                self._reply("[MSG:Caution: Unlocked]")
                self.state, self.locked = "Idle", False
            self._reply("ok")
        elif line == "$I":
            self._reply(f"[VER:1.1h.20190825:{self.build_info}]")
            self._reply("[OPT:V,15,128]")
            self._reply("ok")
        elif line in ("$G", "$#", "$N", "$C"):
            self._reply("ok")
        else:
            self._reply("error:3")

    def _gcode(self, line: str) -> None:
        if self.state == "Alarm":
            self._reply("error:9")
            return
        compact = line.replace(" ", "")
        words = _WORD.findall(compact)
        if "".join(letter + number for letter, number in words) != compact:
            self._reply("error:1" if compact and not compact[0].isalpha() else "error:2")
            return
        letters = [letter for letter, _ in words]
        if len(set(letters) - {"G"}) != len([letter for letter in letters if letter != "G"]):
            self._reply("error:25")
            return
        axes = {letter: float(number) for letter, number in words if letter in "XYZ"}
        coolant = {7.0: {"mist": True}, 8.0: {"flood": True}, 9.0: {"mist": False, "flood": False}}
        outputs = [coolant[float(number)] for letter, number in words if letter == "M" and float(number) in coolant]
        if any(letter == "M" for letter in letters) and (len(outputs) != 1 or len(words) != 1):
            self._reply("error:20")  # of the M codes only the coolant ones, alone on their line, are simulated
            return
        if outputs:
            # GRBL synchronises a coolant change with the planner: it switches, and answers,
            # once the motion queued before it is done.
            self._pending_outputs = outputs[0]
            self._apply_outputs_when_idle()
            return
        motion = None
        for letter, number in words:
            if letter == "G":
                code = float(number)
                if code in (0.0, 1.0):
                    motion = int(code)
                elif code == 90.0:
                    self.absolute = True
                elif code == 91.0:
                    self.absolute = False
                elif code not in (21.0, 94.0, 17.0, 54.0):
                    self._reply("error:20")
                    return
            elif letter == "F":
                self.feed = float(number)
            elif letter not in "XYZ":
                self._reply("error:20")
                return
        if axes:
            if motion == 1 and self.feed is None:
                self._reply("error:22")
                return
            base = self.queue[-1] if self.queue else (self.segment.end if self.segment is not None else self.position)
            target = np.array(base, float)
            for index, axis in enumerate("XYZ"):
                if axis in axes:
                    target[index] = axes[axis] if self.absolute else target[index] + axes[axis]
            travel = np.array([self.settings[130 + i] for i in range(3)])
            if self.settings[20] and (np.any(target > 0.0) or np.any(target < -travel)):
                self._alarm(2)
                return
            self.queue.append(target)
        self._reply("ok")

    # -- time ---------------------------------------------------------------------------

    def _apply_outputs_when_idle(self) -> None:
        if self._pending_outputs is None or self.segment is not None or self.queue:
            return
        changes, self._pending_outputs = self._pending_outputs, None
        for output, on in changes.items():
            if self.outputs[output] != on:
                self.outputs[output] = on
                for listener in self.output_listeners:
                    listener(output, on)
        self._reply("ok")

    def tick(self, now: float) -> None:
        self._apply_outputs_when_idle()
        if "garbage" in self._faults:
            self.send(bytes(self._garbage.choice(b"abcdefXYZ<>|:0123456789") for _ in range(16)))
        if self.homing_until is not None and now >= self.homing_until:
            self.homing_until = None
            self.position = np.zeros(3)
            self.state, self.locked, self.homed = "Idle", False, True
            self._notify()
            self._reply("ok")
        if self.segment is not None:
            self._advance(now)
        if self.segment is None and self.queue and self.state in ("Idle", "Run"):
            self._start(self.queue.pop(0), now)

    def _start(self, target: np.ndarray, now: float) -> None:
        if "miss_target" in self._faults:
            target = target + np.asarray(self._faults.pop("miss_target").get("offset_mm", (0.05, 0.0, 0.0)))
        if "stall" in self._faults:
            self._faults.pop("stall")
            self.segment = StraightMove(self.position, target, 1e-6, 1e-6, now)
            self.state = "Run"
            return
        if self.instant:
            self.position = target
            self.state = "Idle"
            self._notify()
            return
        delta = target - self.position
        length = float(np.linalg.norm(delta))
        if length == 0:
            return
        share = np.abs(delta) / length
        moving = share > 0
        rates = np.array([self.settings[110 + i] for i in range(3)]) / 60.0
        accelerations = np.array([self.settings[120 + i] for i in range(3)])
        speed = min(float(np.min(rates[moving] / share[moving])), (self.feed or rates.min() * 60) / 60.0)
        acceleration = float(np.min(accelerations[moving] / share[moving]))
        self.segment = StraightMove(self.position, target, speed, acceleration, now)
        self.motion_s += self.segment.duration
        self.state = "Run"

    def _advance(self, now: float) -> None:
        segment = self.segment
        if segment is None:
            return
        progress = segment.travelled(now)[0] / segment.length if segment.length else 1.0
        if "alarm_mid_move" in self._faults and progress >= self._faults["alarm_mid_move"].get("at", 0.5):
            code = self._faults.pop("alarm_mid_move").get("code", 1)
            self.position, self.segment, self.queue = segment.position(now), None, []
            self._notify()
            self._alarm(code)
            return
        if "disconnect_mid_move" in self._faults and progress >= self._faults["disconnect_mid_move"].get("at", 0.5):
            self._faults.pop("disconnect_mid_move")
            self.position, self.segment = segment.position(now), None
            self.state = "Disconnected"
            self._notify()
            self.disconnect()
            return
        self._notify(segment.position(now))
        if segment.finished(now):
            self.position = segment.position(now)
            self.segment = None
            if self.state == "Run":
                self.state = "Idle"

    def _notify(self, position: np.ndarray | None = None) -> None:
        if self.listener is not None:
            self.listener(self.position if position is None else position)
