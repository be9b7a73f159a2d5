"""The stage contract, the base class every driver extends, soft limits and motion-time estimates."""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from drivers.stage.errors import LimitViolation, MotionIncomplete, MoveTimeout, NotHomedError, ReplyTimeout

if TYPE_CHECKING:
    from typing_extensions import Self

# A position or move in millimetres, one value per axis.
Millimetres = Sequence[float] | np.ndarray


@dataclass(frozen=True)
class AxisLimits:
    """Soft travel limits of one axis, mm (inclusive)."""

    name: str
    minimum_mm: float
    maximum_mm: float

    def __post_init__(self) -> None:
        if not self.minimum_mm < self.maximum_mm:
            raise ValueError(f"axis {self.name}: minimum {self.minimum_mm} must be below maximum {self.maximum_mm}")


@dataclass(frozen=True)
class Approach:
    """The side every target is reached from on every axis, so that backlash (the lost motion
    of a screw or belt when an axis reverses) never enters a position: ``side`` +1 from below,
    -1 from above, 0 from wherever the stage is (a closed-loop stage). An axis that would
    arrive from the wrong side first goes ``overshoot_mm`` past the target."""

    side: int = 0
    overshoot_mm: float = 1.0

    def __post_init__(self) -> None:
        if self.side not in (-1, 0, 1):
            raise ValueError(f"approach side must be -1, 0 or +1, got {self.side}")
        if self.overshoot_mm <= 0:
            raise ValueError(f"the approach overshoot must be positive, got {self.overshoot_mm} mm")

    def pre_position(self, start_mm: np.ndarray, target_mm: np.ndarray, limits: Sequence[AxisLimits]) -> np.ndarray | None:
        """Where to go first so every axis then arrives from ``side``; None when none needs to.
        LimitViolation when an axis cannot arrive from that side inside its soft limits."""
        if self.side == 0:
            return None
        against = self.side * (np.asarray(target_mm, float) - np.asarray(start_mm, float)) < -1e-9
        if not against.any():
            return None
        pre = np.array(target_mm, float)
        for index in np.flatnonzero(against).tolist():
            axis = limits[index]
            pre[index] = float(np.clip(pre[index] - self.side * self.overshoot_mm, axis.minimum_mm, axis.maximum_mm))
            if pre[index] == target_mm[index]:
                edge = "minimum" if self.side > 0 else "maximum"
                raise LimitViolation(
                    f"target {axis.name}={target_mm[index]:.3f} mm is at the {edge} soft limit and cannot be approached from"
                    f" the {'positive' if self.side > 0 else 'negative'} side; no command was sent"
                )
        return pre


def check_limits(target_mm: np.ndarray, limits: Sequence[AxisLimits]) -> None:
    """Raise LimitViolation naming the first axis whose target is outside its limits."""
    if len(target_mm) != len(limits):
        raise LimitViolation(f"a target needs {len(limits)} coordinates ({', '.join(a.name for a in limits)}), got {len(target_mm)}")
    for value, axis in zip(target_mm, limits, strict=True):
        if not np.isfinite(value):
            raise LimitViolation(f"target {axis.name}={value} mm is not a number; no command was sent")
        if value < axis.minimum_mm or value > axis.maximum_mm:
            raise LimitViolation(
                f"target {axis.name}={value:.3f} mm is outside the soft limits [{axis.minimum_mm:g}, {axis.maximum_mm:g}] mm"
                f" of axis {axis.name}; no command was sent"
            )


def units_inside(target_mm: float, unit_mm: float, axis: AxisLimits) -> int:
    """``target_mm`` in whole device units of ``unit_mm`` (microsteps, encoder counts, the
    last decimal of a G-code word): the nearest, except that a target at a soft limit is
    never rounded past it, so no byte sent ever names a position outside the limits."""
    units = round(target_mm / unit_mm)
    lowest, highest = math.ceil(axis.minimum_mm / unit_mm), math.floor(axis.maximum_mm / unit_mm)
    if lowest <= highest:
        units = min(max(units, lowest), highest)
    return units


def trapezoid_time_s(distance_mm: float, speed_mm_s: float, acceleration_mm_s2: float) -> float:
    """Duration of a rest-to-rest move under a trapezoidal (or triangular) velocity profile."""
    distance_mm = abs(distance_mm)
    if distance_mm == 0:
        return 0.0
    ramp_distance = speed_mm_s**2 / acceleration_mm_s2
    if distance_mm >= ramp_distance:
        return distance_mm / speed_mm_s + speed_mm_s / acceleration_mm_s2
    return 2.0 * np.sqrt(distance_mm / acceleration_mm_s2)


def straight_move_time_s(
    start_mm: np.ndarray,
    target_mm: np.ndarray,
    speeds_mm_s: np.ndarray,
    accelerations_mm_s2: np.ndarray,
    feed_mm_s: float | None = None,
) -> float:
    """Time of a coordinated straight move whose speed and acceleration along the path are
    limited by every axis (an axis moving a fraction u of the path may use v_i / u)."""
    delta = np.asarray(target_mm, float) - np.asarray(start_mm, float)
    length = float(np.linalg.norm(delta))
    if length == 0:
        return 0.0
    share = np.abs(delta) / length
    moving = share > 1e-9  # an axis with a billionth of the path never limits it (and v / u would overflow)
    speed = float(np.min(np.asarray(speeds_mm_s)[moving] / share[moving]))
    if feed_mm_s is not None:
        speed = min(speed, feed_mm_s)
    acceleration = float(np.min(np.asarray(accelerations_mm_s2)[moving] / share[moving]))
    return trapezoid_time_s(length, speed, acceleration)


# How often a stage is polled once a move is expected to have ended (see wait_idle).
FINAL_POLL_INTERVAL_S = 0.005


def move_timeout_s(expected_s: float, margin_s: float = 1.0, factor: float = 1.5) -> float:
    """How long to wait for a move expected to take ``expected_s``: never fixed, never forever."""
    return factor * expected_s + margin_s


@dataclass(frozen=True)
class StageStatus:
    """A device-independent snapshot: ``state`` is the device's own word (e.g. GRBL's
    'Idle'), ``idle`` whether it is at rest and ready, ``homed`` whether its position is
    trusted, ``alarm`` the active alarm text or None."""

    state: str
    position_mm: np.ndarray
    idle: bool
    homed: bool
    alarm: str | None = None


@runtime_checkable
class Stage(Protocol):
    """A motorised translation stage: the whole contract every caller may use.

    Millimetres at this boundary, always. ``limits`` are the soft limits, checked before any
    byte of a move is sent; a move is done when the device is at rest, its read-back is within
    ``tolerance_mm`` of the target, and ``settle_s`` has passed; every axis arrives from
    ``approach``'s side. ``clear_alarm`` is only ever called on a user's explicit request.
    ``identity`` is what the controller says it is (version, serial numbers), whatever port
    it is on.
    """

    axes: tuple[str, ...]
    limits: list[AxisLimits]
    tolerance_mm: float
    settle_s: float
    approach: Approach
    # What the driver found as it connected that the user should know, and a motion it found
    # under way and held (None when the stage was at rest).
    warnings: Sequence[str]
    found_moving: str | None

    def home(self) -> None: ...

    def move_to(self, position_mm: Millimetres, wait: bool = True) -> np.ndarray: ...

    def move_by(self, delta_mm: Millimetres, wait: bool = True) -> np.ndarray: ...

    def position(self) -> np.ndarray: ...

    def wait_idle(self, timeout_s: float, expected_s: float = 0.0) -> None: ...

    def stop(self) -> None: ...

    def status(self) -> StageStatus: ...

    def clear_alarm(self) -> None: ...

    def identity(self) -> str: ...

    def close(self) -> None: ...

    def __enter__(self) -> Stage: ...

    def __exit__(self, *exc_info: object) -> None: ...


@runtime_checkable
class PulsesOutput(Protocol):
    """A stage controller with an output it can pulse after a move has settled (GRBL's coolant
    outputs, wired to a camera's trigger line)."""

    def pulse_output(self, output: str) -> None: ...


class StageBase(ABC):
    """What every driver shares, written once: soft-limit and homed checks before anything
    is sent, relative moves as absolute targets (a retried command cannot move twice), the
    definition of done, bounded waits, and the context manager.

    A driver sets ``device``, ``axes``, ``limits``, ``tolerance_mm``, ``settle_s`` and
    ``poll_interval_s`` and fills the hooks: ``_move_reference`` (homed, start position),
    ``_move_time_s``, ``_send_target``, ``_at_rest`` (raising the device's alarm), and the
    public ``home``, ``position``, ``status``, ``stop``, ``clear_alarm``, ``identity``, ``close``.
    """

    device: str
    axes: tuple[str, ...]
    limits: list[AxisLimits]
    tolerance_mm: float
    settle_s: float
    poll_interval_s: float
    not_homed_detail: str = ""
    approach: Approach = Approach()
    # What the driver found on connect that the user should know (set by the driver).
    warnings: Sequence[str] = ()
    found_moving: str | None = None

    # -- hooks ------------------------------------------------------------------------

    @abstractmethod
    def _move_reference(self) -> tuple[bool, np.ndarray | None]:
        """(homed, the position a move starts from, mm); the start may be None when not homed."""

    @abstractmethod
    def _move_time_s(self, start_mm: np.ndarray, target_mm: np.ndarray) -> float:
        """The expected duration of the move from ``start_mm`` to ``target_mm``."""

    @abstractmethod
    def _send_target(self, target_mm: np.ndarray) -> None:
        """Command the absolute move (the target is inside the limits and the stage homed)."""

    @abstractmethod
    def _at_rest(self) -> bool:
        """One poll: True when every axis is at rest; raises DeviceAlarm on an alarm or fault."""

    @abstractmethod
    def home(self) -> None: ...

    @abstractmethod
    def position(self) -> np.ndarray: ...

    @abstractmethod
    def status(self) -> StageStatus: ...

    @abstractmethod
    def stop(self) -> None: ...

    @abstractmethod
    def clear_alarm(self) -> None: ...

    @abstractmethod
    def identity(self) -> str: ...

    @abstractmethod
    def close(self) -> None: ...

    # -- what every driver shares -----------------------------------------------------

    def move_to(self, position_mm: Millimetres, wait: bool = True) -> np.ndarray:
        """Move to an absolute position (mm), arriving from ``approach``'s side; returns the
        read-back once done (the target itself when ``wait`` is False)."""
        target = np.asarray(position_mm, dtype=float)
        check_limits(target, self.limits)
        homed, start = self._move_reference()
        if not homed or start is None:
            raise NotHomedError(f"{self.device}: the stage is not homed{self.not_homed_detail}; home it before moving")
        pre = self.approach.pre_position(start, target, self.limits)
        if pre is not None:
            self._send_target(pre)
            pre_s = self._move_time_s(start, pre)
            self._complete_move(pre, move_timeout_s(pre_s), settle=False, expected_s=pre_s)
            start = pre
        expected_s = self._move_time_s(start, target)
        self._send_target(target)
        if not wait:
            return target
        return self._complete_move(target, move_timeout_s(expected_s), expected_s=expected_s)

    def move_by(self, delta_mm: Millimetres, wait: bool = True) -> np.ndarray:
        """Move relative to the current read-back, sent as an absolute target."""
        return self.move_to(self.position() + np.asarray(delta_mm, dtype=float), wait=wait)

    def wait_idle(self, timeout_s: float, expected_s: float = 0.0) -> None:
        """Poll until at rest; DeviceAlarm on an alarm, ReplyTimeout at the deadline.

        Polls every ``poll_interval_s`` while the move is expected to run (``expected_s``, from
        now) and at its expected end; from then on, for up to two poll intervals, every
        ``FINAL_POLL_INTERVAL_S``, so that the end of a move is seen within milliseconds of it
        rather than within a poll interval (measured on the simulated GRBL stage: 10 ms lost a
        move at its 20 ms interval; a real controller's 200 ms interval would lose 100 ms on
        average)."""
        started = time.monotonic()
        deadline = started + timeout_s
        expected_end = started + expected_s
        fine_until = expected_end + 2 * self.poll_interval_s
        while not self._at_rest():
            now = time.monotonic()
            if now > deadline:
                raise ReplyTimeout(f"{self.device}: still moving after {timeout_s:.1f} s")
            if now < expected_end:
                pause = min(self.poll_interval_s, expected_end - now)
            elif now < fine_until:
                pause = min(self.poll_interval_s, FINAL_POLL_INTERVAL_S)
            else:
                pause = self.poll_interval_s
            if pause > 0:
                time.sleep(pause)

    def _complete_move(self, target_mm: np.ndarray, timeout_s: float, settle: bool = True, expected_s: float = 0.0) -> np.ndarray:
        """What "done" means for every driver: the device at rest within ``timeout_s`` (else
        the stage is stopped and ReplyTimeout raised), the read-back within
        ``tolerance_mm`` of the target (else MotionIncomplete), then ``settle_s``."""
        try:
            self.wait_idle(timeout_s, expected_s)
        except ReplyTimeout:
            self.stop()
            raise MoveTimeout(
                f"{self.device}: the move to {target_mm.tolist()} mm did not finish within {timeout_s:.1f} s; the stage was stopped"
            ) from None
        read_back = self.position()
        error = float(np.max(np.abs(read_back - target_mm)))
        if error > self.tolerance_mm:
            raise MotionIncomplete(
                f"{self.device}: read-back {np.round(read_back, 5).tolist()} mm is {error:.4f} mm from the target"
                f" {target_mm.tolist()} mm (tolerance {self.tolerance_mm} mm)"
            )
        if settle:
            time.sleep(self.settle_s)
        return read_back

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
