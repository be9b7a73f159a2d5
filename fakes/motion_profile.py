"""Motion profiles shared by the stage simulators."""

from __future__ import annotations

import numpy as np


class StraightMove:
    """A straight move from ``start`` to ``end`` beginning at ``t0`` with a trapezoidal
    speed profile (``speed`` mm/s, ``acceleration`` mm/s^2), which a feed hold
    (``hold_at``) ends early with a deceleration at the same rate."""

    def __init__(self, start: np.ndarray, end: np.ndarray, speed: float, acceleration: float, t0: float) -> None:
        self.start, self.end, self.t0 = np.asarray(start, float), np.asarray(end, float), t0
        self.length = float(np.linalg.norm(self.end - self.start))
        self.direction = (self.end - self.start) / self.length if self.length else np.zeros(3)
        self.acceleration = acceleration
        self.speed = min(speed, np.sqrt(self.length * acceleration)) if self.length else 0.0
        ramp = self.speed / acceleration if acceleration else 0.0
        cruise = (self.length - self.speed * ramp) / self.speed if self.speed else 0.0
        self.ramp, self.duration = ramp, 2 * ramp + max(cruise, 0.0)
        self.hold_at: float | None = None

    def travelled(self, t: float) -> tuple[float, float]:
        """(distance along the segment, speed) at time t."""
        if self.hold_at is not None and t > self.hold_at:
            s_hold, v_hold = self._profile(self.hold_at)
            stop = v_hold / self.acceleration
            dt = min(t - self.hold_at, stop)
            return min(s_hold + v_hold * dt - 0.5 * self.acceleration * dt * dt, self.length), v_hold - self.acceleration * dt
        return self._profile(t)

    def _profile(self, t: float) -> tuple[float, float]:
        t = min(max(t - self.t0, 0.0), self.duration)
        a, v, ramp = self.acceleration, self.speed, self.ramp
        if t < ramp:
            return 0.5 * a * t * t, a * t
        if t < self.duration - ramp:
            return 0.5 * a * ramp * ramp + v * (t - ramp), v
        left = self.duration - t
        return self.length - 0.5 * a * left * left, a * left

    def position(self, t: float) -> np.ndarray:
        return self.start + self.direction * self.travelled(t)[0]

    def finished(self, t: float) -> bool:
        _, speed = self.travelled(t)
        if self.hold_at is not None:
            return speed <= 1e-9
        return t - self.t0 >= self.duration
