"""The stage interface, soft limits and motion-time estimates shared by every driver."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


from drivers.stage.errors import LimitViolation, MotionIncomplete, ReplyTimeout


@dataclass(frozen=True)
class AxisLimits:
    """Soft travel limits of one axis, mm (inclusive)."""

    name: str
    minimum_mm: float
    maximum_mm: float

    def __post_init__(self) -> None:
        if not self.minimum_mm < self.maximum_mm:
            raise ValueError(f"axis {self.name}: minimum {self.minimum_mm} must be below maximum {self.maximum_mm}")


def check_limits(target_mm: np.ndarray, limits: Sequence[AxisLimits]) -> None:
    """Raise LimitViolation naming the first axis whose target is outside its limits."""
    if len(target_mm) != len(limits):
        raise ValueError(f"a target needs {len(limits)} coordinates ({', '.join(a.name for a in limits)}), got {len(target_mm)}")
    for value, axis in zip(target_mm, limits):
        if not np.isfinite(value):
            raise LimitViolation(f"target {axis.name}={value} mm is not a number; no command was sent")
        if value < axis.minimum_mm or value > axis.maximum_mm:
            raise LimitViolation(
                f"target {axis.name}={value:.3f} mm is outside the soft limits [{axis.minimum_mm:g}, {axis.maximum_mm:g}] mm"
                f" of axis {axis.name}; no command was sent"
            )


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
    start_mm: np.ndarray, target_mm: np.ndarray, speeds_mm_s: np.ndarray, accelerations_mm_s2: np.ndarray,
    feed_mm_s: float | None = None,
) -> float:
    """Time of a coordinated straight move whose speed and acceleration along the path are
    limited by every axis (an axis moving a fraction u of the path may use v_i / u)."""
    delta = np.asarray(target_mm, float) - np.asarray(start_mm, float)
    length = float(np.linalg.norm(delta))
    if length == 0:
        return 0.0
    share = np.abs(delta) / length
    moving = share > 0
    speed = float(np.min(np.asarray(speeds_mm_s)[moving] / share[moving]))
    if feed_mm_s is not None:
        speed = min(speed, feed_mm_s)
    acceleration = float(np.min(np.asarray(accelerations_mm_s2)[moving] / share[moving]))
    return trapezoid_time_s(length, speed, acceleration)


def move_timeout_s(expected_s: float, margin_s: float = 1.0, factor: float = 1.5) -> float:
    """How long to wait for a move expected to take ``expected_s``: never fixed, never forever."""
    return factor * expected_s + margin_s


def complete_move(stage, target_mm: np.ndarray, timeout_s: float, device: str) -> np.ndarray:
    """What "done" means for every driver: the device at rest within ``timeout_s`` (else
    the stage is stopped and ReplyTimeout raised), the read-back within the stage's
    ``tolerance_mm`` of the target (else MotionIncomplete), then its ``settle_s``.
    Returns the read-back (mm)."""
    try:
        stage.wait_idle(timeout_s)
    except ReplyTimeout:
        stage.stop()
        raise ReplyTimeout(
            f"{device}: the move to {target_mm.tolist()} mm did not finish within {timeout_s:.1f} s; the stage was stopped"
        ) from None
    read_back = stage.position()
    error = float(np.max(np.abs(read_back - target_mm)))
    if error > stage.tolerance_mm:
        raise MotionIncomplete(
            f"{device}: read-back {np.round(read_back, 5).tolist()} mm is {error:.4f} mm from the target"
            f" {target_mm.tolist()} mm (tolerance {stage.tolerance_mm} mm)"
        )
    time.sleep(stage.settle_s)
    return read_back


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
    """A motorised translation stage; millimetres at this boundary, always."""

    axes: tuple[str, ...]

    def home(self) -> None: ...

    def move_to(self, position_mm: Sequence[float]) -> np.ndarray: ...

    def move_by(self, delta_mm: Sequence[float]) -> np.ndarray: ...

    def position(self) -> np.ndarray: ...

    def wait_idle(self, timeout_s: float) -> None: ...

    def stop(self) -> None: ...

    def status(self) -> StageStatus: ...

    def close(self) -> None: ...

    def __enter__(self) -> Stage: ...

    def __exit__(self, *exc_info) -> None: ...
