"""When a move is seen done: polling at the stage's interval while it runs, finely from its
expected end (on a virtual clock, so that no timing of this machine is judged)."""

import numpy as np
import pytest

from drivers.stage import base
from drivers.stage.base import FINAL_POLL_INTERVAL_S, AxisLimits, StageBase


class VirtualClock:
    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now += seconds


class ClockedStage(StageBase):
    """The smallest device: at rest once the virtual clock passes the move's end."""

    device = "clocked"
    axes = ("x",)
    tolerance_mm = 0.01
    settle_s = 0.0

    def __init__(self, clock: VirtualClock, poll_interval_s: float, move_ends_s: float) -> None:
        self.clock, self.poll_interval_s, self.move_ends_s = clock, poll_interval_s, move_ends_s
        self.limits = [AxisLimits("x", 0.0, 100.0)]
        self.polls: list[float] = []

    def _at_rest(self) -> bool:
        self.polls.append(self.clock.now)
        return self.clock.now >= self.move_ends_s

    def _move_reference(self):
        return True, np.zeros(1)

    def _move_time_s(self, start_mm, target_mm):
        return 0.5

    def _send_target(self, target_mm) -> None: ...
    def home(self) -> None: ...
    def position(self):
        return np.zeros(1)

    def status(self):
        raise NotImplementedError

    def stop(self) -> None: ...
    def clear_alarm(self) -> None: ...
    def identity(self) -> str:
        return "clocked"

    def close(self) -> None: ...


@pytest.fixture
def clock(monkeypatch):
    clock = VirtualClock()
    monkeypatch.setattr(base.time, "monotonic", clock.monotonic)
    monkeypatch.setattr(base.time, "sleep", clock.sleep)
    return clock


@pytest.mark.parametrize("late_s", [0.0, 0.003, 0.03])
def test_the_end_of_a_move_is_seen_within_the_fine_interval_not_a_poll_interval(clock, late_s):
    stage = ClockedStage(clock, poll_interval_s=0.2, move_ends_s=0.5 + late_s)
    stage.wait_idle(timeout_s=5.0, expected_s=0.5)
    assert clock.now - stage.move_ends_s <= FINAL_POLL_INTERVAL_S + 1e-9
    during_move = [t for t in stage.polls if t < 0.5]
    assert during_move == pytest.approx([0.0, 0.2, 0.4])  # the usual interval while it runs


def test_a_move_far_longer_than_expected_goes_back_to_the_usual_interval(clock):
    stage = ClockedStage(clock, poll_interval_s=0.2, move_ends_s=3.0)
    stage.wait_idle(timeout_s=5.0, expected_s=0.5)
    after_fine_window = np.diff([t for t in stage.polls if t > 0.5 + 2 * 0.2 + 1e-9])
    assert len(after_fine_window) > 5 and np.allclose(after_fine_window, 0.2)
    assert len(stage.polls) < 3 + 80 + 15  # not 5 ms polls for 2.5 s
