"""The Zaber ASCII driver against the Zaber simulator on a real pseudo-terminal."""

import contextlib
import time

import numpy as np
import pytest

from drivers.stage import CommandRejected, DeviceAlarm, Disconnected, LimitViolation, MotionIncomplete, NotHomedError, ReplyTimeout, Stage
from drivers.stage import zaber_codec as codec
from drivers.stage.zaber import ZaberAxis, ZaberStage
from fakes.zaber_sim import ZaberSimulator

MICROSTEP_MM = 0.0001


def axes(speed_mm_s=40.0):
    return [ZaberAxis(name, device, 1, MICROSTEP_MM, 0.0, 190.0, speed_mm_s, 400.0) for name, device in (("x", 1), ("y", 2), ("z", 3))]


@pytest.fixture
def sim():
    with ZaberSimulator() as simulator:
        yield simulator


@pytest.fixture
def stage(sim):
    with ZaberStage(sim.port, axes(), settle_s=0.0, reply_timeout_s=0.5) as driver:
        driver.home()
        yield driver


def moves(sim):
    return [line for line in sim.lines if " move " in line]


def test_home_absolute_and_relative_moves_in_microsteps(stage, sim):
    assert isinstance(stage, Stage)
    np.testing.assert_allclose(stage.move_to([10.0, 20.0, 30.5]), [10.0, 20.0, 30.5])
    np.testing.assert_allclose(stage.move_by([1.25, -0.5, 0.0]), [11.25, 19.5, 30.5])
    assert moves(sim)[-3:] == ["/1 1 move abs 112500", "/2 1 move abs 195000", "/3 1 move abs 305000"]
    assert stage.status().homed and stage.status().idle


def test_no_reference_position_refuses_motion_and_sends_no_move(sim):
    with ZaberStage(sim.port, axes(), reply_timeout_s=0.5) as stage:
        assert not stage.status().homed
        with pytest.raises(NotHomedError, match="no reference position"):
            stage.move_to([1.0, 1.0, 1.0])
    assert moves(sim) == []


def test_a_soft_limit_violation_sends_nothing(stage, sim):
    sent = bytes(sim.received)
    with pytest.raises(LimitViolation, match=r"target y=190.500 mm is outside the soft limits \[0, 190\] mm"):
        stage.move_to([1.0, 190.5, 1.0])
    assert bytes(sim.received) == sent


def test_stop_mid_move_leaves_the_stage_at_rest_between_start_and_target():
    with ZaberSimulator() as sim, ZaberStage(sim.port, axes(speed_mm_s=10.0), settle_s=0.0, reply_timeout_s=0.5) as stage:
        sim.axes[(1, 1)].speed = 100_000.0  # 10 mm/s
        stage.home()
        stage.move_to([150.0, 0.0, 0.0], wait=False)
        time.sleep(0.2)
        stage.stop()
        status = stage.status()
        assert status.idle and 0.0 < status.position_mm[0] < 150.0
        assert all(axis.move is None for axis in sim.axes.values())


@pytest.mark.parametrize("fault, flag, text", [("stall", "FS", "stalled and stopped"), ("limit_hit", "WL", "unexpected limit trigger")])
def test_faults_mid_move_raise_with_the_device_flag(stage, sim, fault, flag, text):
    sim.inject(fault, at=0.3)
    with pytest.raises(DeviceAlarm, match=f"alarm {flag}: {text}") as raised:
        stage.move_to([100.0, 0.0, 0.0])
    assert raised.value.code == flag
    assert sim.axes[(1, 1)].move is None and 0 < sim.axes[(1, 1)].position < 1_000_000
    stage.clear_alarm()
    assert "/1 warnings clear" in sim.lines


def test_an_inactive_peripheral_is_an_alarm_not_a_silent_refusal(stage, sim):
    sim.inject("peripheral_inactive")
    with pytest.raises(DeviceAlarm, match="alarm FZ: peripheral inactive"):
        stage.move_to([5.0, 5.0, 5.0])


@pytest.mark.parametrize("faults", [["no_reply"], ["no_reply", "garbage"]])
def test_silent_or_babbling_devices_time_out(stage, sim, faults):
    for fault in faults:
        sim.inject(fault)
    started = time.monotonic()
    with pytest.raises(ReplyTimeout):
        stage.position()
    assert time.monotonic() - started < 0.8


def test_slow_replies_and_disconnects(stage, sim):
    sim.inject("slow_replies", delay_s=0.2)
    np.testing.assert_allclose(stage.position(), [0.0, 0.0, 0.0])
    sim.inject("slow_replies", delay_s=0.0)
    sim.inject("disconnect_mid_move", at=0.3)
    with pytest.raises(Disconnected):
        stage.move_to([100.0, 100.0, 100.0])


def test_a_missed_target_and_a_rejected_command_are_reported(stage, sim):
    sim.inject("miss_target", steps=500)
    with pytest.raises(MotionIncomplete, match=r"0.0500 mm from the target"):
        stage.move_to([1.0, 1.0, 1.0])
    with pytest.raises(CommandRejected, match="BADCOMMAND"):
        stage._ask(stage.zaber_axes[0], "fly away")


def test_reply_parsing():
    reply = codec.parse_reply("@01 1 OK BUSY WR 12345")
    assert (reply.device, reply.axis, reply.accepted, reply.busy, reply.flag, reply.data) == (1, 1, True, True, "WR", "12345")
    assert codec.parse_reply("@02 0 RJ IDLE -- BADDATA").accepted is False
    assert codec.parse_reply("!01 1 IDLE --") is None and codec.parse_reply("#01 0 info") is None
    assert codec.parse_reply("@1 1 OK IDLE -- 0") is None


def test_alerts_are_parsed_and_a_fault_alert_is_raised(sim):
    assert codec.parse_alert("!01 1 IDLE FS") == codec.Alert(1, 1, False, "FS", "")
    assert codec.parse_alert("@01 1 OK IDLE -- 0") is None
    with ZaberStage(sim.port, axes(), settle_s=0.0, reply_timeout_s=0.5, alerts=True) as stage:
        assert sim.alerts
        stage.home()
        np.testing.assert_allclose(stage.move_to([2.0, 2.0, 2.0]), [2.0, 2.0, 2.0])
        sim.inject("stall", at=0.3)
        with pytest.raises(DeviceAlarm, match="alarm FS: stalled and stopped"):
            stage.move_to([120.0, 2.0, 2.0])


def test_a_reply_without_the_data_it_should_carry_is_malformed_not_an_index_error():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from drivers.stage import MalformedReply
    from drivers.stage import zaber_codec as codec

    reply = codec.parse_reply("@01 1 OK IDLE --")  # seen: a position query answered with no data
    with pytest.raises(MalformedReply, match="replied '' where a position was expected"):
        reply.integer("a position")
    assert codec.parse_reply("@01 1 OK IDLE -- -12345").integer("a position") == -12345
    with pytest.raises(MalformedReply):
        codec.parse_reply("@01 1 OK IDLE -- ١٢").integer("a position")

    @settings(max_examples=2000, deadline=None, derandomize=True)
    @given(st.text(alphabet=st.sampled_from(list("@!01 29OKRJIDLEBUSY-WRFS.١")), max_size=40))
    def any_line(line):
        parsed = codec.parse_reply(line)
        codec.parse_alert(line)
        if parsed is not None:
            with contextlib.suppress(MalformedReply):  # malformed is an answer; any other error is a bug
                parsed.integer("a position")

    any_line()


def test_connecting_to_a_moving_stage_stops_it_and_says_so():
    with ZaberSimulator() as sim:
        sim.axes[(1, 1)].speed = 100_000.0  # 10 mm/s
        first = ZaberStage(sim.port, axes(speed_mm_s=10.0), settle_s=0.0, reply_timeout_s=0.5)
        first.home()
        first.move_to([150.0, 0.0, 0.0], wait=False)
        deadline = time.monotonic() + 5.0
        while first.position()[0] < 1.0:  # under way
            assert time.monotonic() < deadline, "the move never started"
        first.close()  # the command that started the move is gone; the stage still moves
        with ZaberStage(sim.port, axes(speed_mm_s=10.0), settle_s=0.0, reply_timeout_s=0.5) as second:
            assert second.found_moving.startswith("Zaber: the stage was moving (at [") and "it was stopped" in second.found_moving
            assert second.warnings == [second.found_moving]
            status = second.status()
            assert status.idle and 1.0 < status.position_mm[0] < 150.0
        with ZaberStage(sim.port, axes(), settle_s=0.0, reply_timeout_s=0.5) as third:
            assert third.found_moving is None and third.warnings == []
