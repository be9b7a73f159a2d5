"""Never outside the envelope: random soft limits, approach settings and absolute or relative
targets (inside, on and beyond the limits) against each real driver on its simulator. What
the simulator receives (the G-code lines and Zaber commands on the pseudo-terminal, the SDO
writes the simulated drives take from the virtual CAN bus) never names a position outside the
limits, and a target outside them is refused with nothing sent.
"""

from __future__ import annotations

from typing import Any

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
# The drivers' reply, write and SDO timeouts here: what is checked is the envelope, not how
# fast a simulator answers, and on a loaded 2-core machine a simulator thread was once kept
# from reading its pseudo-terminal for the drivers' default second (a "Write timeout").
LOADED_MACHINE_TIMEOUT_S = 10.0
TARGET_POSITION = 0x607A


class Received:
    """What a simulator was sent: ``count()`` marks where its record stands, ``since(mark)``
    lists the targets (axis index, mm) sent after the mark."""

    def count(self) -> Any:
        raise NotImplementedError

    def since(self, start: Any) -> list[tuple[int, float]]:
        raise NotImplementedError


def grbl_targets(line: str) -> list[tuple[int, float]]:
    if not line.startswith("G90 G1 "):
        return []
    return [("XYZ".index(word[0]), float(word[1:])) for word in line.split()[2:] if word[0] in "XYZ"]


@pytest.fixture(scope="module")
def grbl():
    with GrblSimulator(instant=True, max_travel_mm=(300.0, 300.0, 300.0)) as simulator:
        stage = GrblStage(simulator.port, settle_s=0.0, poll_interval_s=0.0, reply_timeout_s=LOADED_MACHINE_TIMEOUT_S)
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
        stage = ZaberStage(simulator.port, axes, settle_s=0.0, poll_interval_s=0.0, reply_timeout_s=LOADED_MACHINE_TIMEOUT_S)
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
    with Cia402Simulator(channel, instant=True) as simulator:
        # Heartbeat loss has its own tests; here a slow heartbeat keeps a loaded machine's pauses
        # from reading as a lost drive while the envelope is what is checked.
        stage = Cia402Stage(
            {"interface": "virtual", "channel": channel}, axes, settle_s=0.0, heartbeat_ms=500, sdo_timeout_s=LOADED_MACHINE_TIMEOUT_S
        )
        stage.home()

        class FromDrives(Received):
            """The target positions each simulated drive's SDO server took from the bus: a
            write is recorded before its confirmation is sent, so a move that returned has
            all of its writes here (a listener on the bus would see them late)."""

            def count(self):  # where each drive's record stands: moves of other drives interleave
                return tuple(len(drive.writes) for _, drive in sorted(simulator.axes.items()))

            def since(self, start) -> list[tuple[int, float]]:
                return [
                    (number, value / counts_per_mm)
                    for number, ((_, drive), first) in enumerate(zip(sorted(simulator.axes.items()), start, strict=True))
                    for index, value in list(drive.writes)[first:]
                    if index == TARGET_POSITION
                ]

        yield stage, FromDrives()
        stage.close()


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
