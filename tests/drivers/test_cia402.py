"""The CiA 402 driver (canopen BaseNode402) against simulated drives on python-can's
virtual bus."""

import itertools
import time

import numpy as np
import pytest

from drivers.stage import DeviceAlarm, Disconnected, LimitViolation, NotHomedError, ReplyTimeout, Stage
from drivers.stage.cia402 import Cia402Axis, Cia402Stage
from fakes.cia402_sim import Cia402Simulator

_channels = itertools.count()
COUNTS_PER_MM = 1000.0
MOTION_OBJECTS = {0x607A, 0x6040}


def axes(speed_mm_s=200.0):
    return [Cia402Axis(name, node, COUNTS_PER_MM, -150.0, 150.0, speed_mm_s, 4000.0) for name, node in (("x", 1), ("y", 2), ("z", 3))]


@pytest.fixture
def channel():
    return f"activecal-test-{next(_channels)}"


@pytest.fixture
def sim(channel):
    with Cia402Simulator(channel, heartbeat_ms=20) as simulator:
        yield simulator


@pytest.fixture
def stage(sim, channel):
    with Cia402Stage({"interface": "virtual", "channel": channel}, axes(), heartbeat_ms=20, settle_s=0.0, sdo_timeout_s=0.2) as driver:
        driver.home()
        yield driver


def motion_writes(sim, since=None):
    return [(node, w) for node, axis in sim.axes.items() for w in axis.writes[(since or {}).get(node, 0) :] if w[0] in MOTION_OBJECTS]


def test_home_then_absolute_and_relative_moves_in_counts(stage, sim):
    assert isinstance(stage, Stage)
    np.testing.assert_allclose(stage.move_to([10.0, -20.0, 30.5]), [10.0, -20.0, 30.5])
    np.testing.assert_allclose(stage.move_by([1.0, 1.0, -0.5]), [11.0, -19.0, 30.0])
    assert [sim.axes[n].target for n in (1, 2, 3)] == [11000, -19000, 30000]
    status = stage.status()
    assert status.idle and status.homed and status.alarm is None
    assert all(axis.state == "OPERATION ENABLED" and axis.mode == 1 for axis in sim.axes.values())


def test_limits_and_homing_are_checked_before_any_motion_object_is_written(sim, channel):
    with Cia402Stage({"interface": "virtual", "channel": channel}, axes(), heartbeat_ms=20, sdo_timeout_s=0.2) as stage:
        with pytest.raises(NotHomedError):
            stage.move_to([1.0, 1.0, 1.0])
        stage.home()
        mark = {node: len(axis.writes) for node, axis in sim.axes.items()}
        with pytest.raises(LimitViolation, match=r"target z=150.100 mm is outside the soft limits"):
            stage.move_to([0.0, 0.0, 150.1])
        assert motion_writes(sim, mark) == []


def test_stop_mid_move_halts_every_drive_between_start_and_target(channel):
    with (
        Cia402Simulator(channel, heartbeat_ms=20) as sim,
        Cia402Stage({"interface": "virtual", "channel": channel}, axes(speed_mm_s=20.0), heartbeat_ms=20, settle_s=0.0) as stage,
    ):
        stage.home()
        stage.move_to([100.0, 0.0, 0.0], wait=False)
        time.sleep(0.3)
        stage.stop()
        status = stage.status()
        assert status.idle and 0.0 < status.position_mm[0] < 100.0
        assert all(axis.move is None for axis in sim.axes.values())


@pytest.mark.parametrize("fault, code", [("fault_mid_move", "0x8611"), ("limit_hit", "0x8612")])
def test_a_drive_fault_mid_move_arrives_as_its_emcy_code_and_needs_an_explicit_reset(stage, sim, fault, code):
    sim.inject(fault, node_id=2, at=0.3)
    started = time.monotonic()
    with pytest.raises(DeviceAlarm, match=f"node 2 alarm {code}") as raised:
        stage.move_to([0.0, 120.0, 0.0])
    assert time.monotonic() - started < 1.5
    assert raised.value.code == code
    assert sim.axes[2].state == "FAULT" and sim.axes[2].move is None
    with pytest.raises(DeviceAlarm):
        stage.position()
    stage.clear_alarm()
    assert sim.axes[2].state == "OPERATION ENABLED"
    np.testing.assert_allclose(stage.move_to([0.0, 0.0, 0.0]), [0.0, 0.0, 0.0])


def test_a_failed_homing_is_an_alarm(sim, channel):
    sim.inject("homing_fail", node_id=1)
    with Cia402Stage({"interface": "virtual", "channel": channel}, axes(), heartbeat_ms=20, sdo_timeout_s=0.2) as stage:
        with pytest.raises(DeviceAlarm, match="homing cycle failed"):
            stage.home()
        assert not stage.homed


def test_heartbeat_loss_is_a_disconnect(stage, sim):
    sim.inject("heartbeat_loss", node_id=3)
    started = time.monotonic()
    with pytest.raises(Disconnected, match="node 3: heartbeat lost"):
        for _ in range(50):
            stage.position()
            time.sleep(0.01)
    assert time.monotonic() - started < 1.0


def test_an_unanswered_sdo_is_a_timeout_and_slow_replies_are_tolerated(stage, sim):
    sim.inject("slow_replies", node_id=1, delay_s=0.02)
    np.testing.assert_allclose(stage.position(), [0.0, 0.0, 0.0])
    sim.inject("no_reply", node_id=1)
    started = time.monotonic()
    with pytest.raises(ReplyTimeout, match="did not answer an SDO request"):
        stage.position()
    assert time.monotonic() - started < 1.0


def test_connecting_to_a_moving_drive_halts_it_before_rewriting_its_profile(channel):
    bus = {"interface": "virtual", "channel": channel}
    with Cia402Simulator(channel, heartbeat_ms=20) as sim:
        first = Cia402Stage(bus, axes(speed_mm_s=20.0), heartbeat_ms=20, settle_s=0.0)
        first.home()
        first.move_to([100.0, 0.0, 0.0], wait=False)
        deadline = time.monotonic() + 5.0
        while first.position()[0] < 1.0:  # under way
            assert time.monotonic() < deadline, "the move never started"
        first.close()
        with Cia402Stage(bus, axes(speed_mm_s=20.0), heartbeat_ms=20, settle_s=0.0) as second:
            assert second.found_moving.startswith("CiA 402: node 1 was moving (at [") and second.found_moving.endswith("it was halted")
            status = second.status()
            assert status.idle and 1.0 < status.position_mm[0] < 100.0
            assert all(axis.move is None for axis in sim.axes.values())
