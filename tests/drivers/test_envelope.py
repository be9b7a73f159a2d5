"""Never outside the envelope: random soft limits, approach settings and absolute or relative
targets (inside, on and beyond the limits) against each real driver on its simulator. What
the simulator receives (the G-code lines and Zaber commands on the pseudo-terminal, the SDO
frames on the virtual CAN bus) never names a position outside the limits, and a target
outside them is refused with nothing sent.
"""

from __future__ import annotations

import threading

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.stage import Approach, AxisLimits, LimitViolation
from drivers.stage.cia402 import Cia402Axis, Cia402Stage
from drivers.stage.grbl import GrblStage
from drivers.stage.zaber import ZaberAxis, ZaberStage
from fakes.cia402_sim import Cia402Simulator
from fakes.grbl_sim import GrblSimulator
from fakes.zaber_sim import ZaberSimulator

# How many random cases each driver gets; the three together, with the plan and script
# properties of tests/rig/test_envelope.py, make over 10,000.
EXAMPLES = {"grbl": 1000, "zaber": 700, "cia402": 300}
# Machine space of each simulator (mm); random limits fall inside it, targets beyond it too.
SPACE = {"grbl": (-300.0, 0.0), "zaber": (0.0, 190.0), "cia402": (-200.0, 200.0)}
FLOAT_SLACK_MM = 1e-9  # a command's value times the unit, in floating point
SDO_DOWNLOAD_4_BYTES = 0x23
TARGET_POSITION = 0x607A


class Received:
    """What a simulator was sent, as targets in mm per axis."""

    def __init__(self) -> None:
        self.targets: list[tuple[int, float]] = []  # (axis index, mm)
        self.lock = threading.Lock()

    def count(self) -> int:
        with self.lock:
            return len(self.targets)

    def since(self, start: int) -> list[tuple[int, float]]:
        with self.lock:
            return self.targets[start:]


def grbl_targets(line: str) -> list[tuple[int, float]]:
    if not line.startswith("G90 G1 "):
        return []
    return [("XYZ".index(word[0]), float(word[1:])) for word in line.split()[2:] if word[0] in "XYZ"]


@pytest.fixture(scope="module")
def grbl():
    with GrblSimulator(instant=True, max_travel_mm=(300.0, 300.0, 300.0)) as simulator:
        stage = GrblStage(simulator.port, settle_s=0.0, poll_interval_s=0.0, reply_timeout_s=1.0)
        stage.home()

        class FromLines(Received):
            def count(self) -> int:
                return len(simulator.lines)

            def since(self, start: int) -> list[tuple[int, float]]:
                return [t for line in simulator.lines[start:] for t in grbl_targets(line)]

        yield stage, FromLines()
        stage.close()


@pytest.fixture(scope="module")
def zaber():
    microstep = 0.0001
    axes = [ZaberAxis(n, d, 1, microstep, 0.0, 190.0, 1e6, 1e9) for n, d in (("x", 1), ("y", 2), ("z", 3))]
    with ZaberSimulator(speed=1e12, acceleration=1e15, limit_max=1_900_001) as simulator:
        stage = ZaberStage(simulator.port, axes, settle_s=0.0, poll_interval_s=0.0)
        stage.home()

        class FromLines(Received):
            def count(self) -> int:
                return len(simulator.lines)

            def since(self, start: int) -> list[tuple[int, float]]:
                found = []
                for line in simulator.lines[start:]:
                    words = line.lstrip("/").split()
                    if len(words) >= 5 and words[2:4] == ["move", "abs"]:
                        found.append((int(words[0]) - 1, int(words[4]) * microstep))
                return found

        yield stage, FromLines()
        stage.close()


@pytest.fixture(scope="module")
def cia402():
    counts_per_mm = 1000.0
    axes = [Cia402Axis(n, i, counts_per_mm, -200.0, 200.0, 1e3, 1e6) for n, i in (("x", 1), ("y", 2), ("z", 3))]
    channel = "envelope-property"
    received = Received()

    def on_frame(message: can.Message) -> None:
        data = message.data
        node = message.arbitration_id - 0x600
        if 1 <= node <= 3 and len(data) == 8 and data[0] == SDO_DOWNLOAD_4_BYTES and int.from_bytes(data[1:3], "little") == TARGET_POSITION:
            with received.lock:
                received.targets.append((node - 1, int.from_bytes(data[4:8], "little", signed=True) / counts_per_mm))

    with Cia402Simulator(channel, instant=True) as simulator:
        listener_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        notifier = can.Notifier(listener_bus, [on_frame], 0.05)
        stage = Cia402Stage({"interface": "virtual", "channel": channel}, axes, settle_s=0.0)
        stage.home()
        yield stage, received
        stage.close()
        notifier.stop()
        listener_bus.shutdown()
        del simulator


@st.composite
def cases(draw, driver: str):
    low, high = SPACE[driver]
    limits = []
    for name in ("x", "y", "z"):
        a = draw(st.floats(low, high, allow_nan=False))
        b = draw(st.floats(low, high, allow_nan=False))
        if abs(a - b) < 0.5:
            b = a + 0.5 if a + 0.5 <= high else a - 0.5
        limits.append(AxisLimits(name, min(a, b), max(a, b)))
    edges = [v for axis in limits for v in (axis.minimum_mm, axis.maximum_mm)]
    coordinate = st.one_of(st.floats(low - 50.0, high + 50.0, allow_nan=False), st.sampled_from(edges))
    moves = draw(st.lists(st.tuples(st.sampled_from(["to", "by"]), st.lists(coordinate, min_size=3, max_size=3)), min_size=1, max_size=3))
    approach = Approach(draw(st.sampled_from([-1, 0, 1])), draw(st.floats(0.01, 20.0)))
    return limits, approach, moves


def inside(limits: list[AxisLimits], axis: int, value: float) -> bool:
    return limits[axis].minimum_mm - FLOAT_SLACK_MM <= value <= limits[axis].maximum_mm + FLOAT_SLACK_MM


@pytest.mark.parametrize("driver", sorted(EXAMPLES))
def test_no_command_naming_a_position_outside_the_soft_limits_ever_reaches_the_device(driver, request):
    stage, received = request.getfixturevalue(driver)

    @settings(max_examples=EXAMPLES[driver], deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(cases(driver))
    def property_(case):
        limits, approach, moves = case
        stage.limits, stage.approach = limits, approach
        for kind, vector in moves:
            before = received.count()
            start = stage.position()
            target = np.asarray(vector) if kind == "to" else start + np.asarray(vector)
            # A relative move is meant from the read-back (the driver reads the same one).
            outside = any(not a.minimum_mm <= v <= a.maximum_mm for a, v in zip(limits, target, strict=True))
            try:
                if kind == "to":
                    stage.move_to(vector)
                else:
                    stage.move_by(vector)
            except LimitViolation:
                assert received.since(before) == [], "a refused move sent something"
                continue
            sent = received.since(before)
            assert sent, "an accepted move sent nothing"
            assert all(inside(limits, axis, value) for axis, value in sent), (limits, sent)
            assert not outside, f"the target {target} outside {limits} was accepted"

    property_()
