"""The GRBL driver against the GRBL simulator on a real pseudo-terminal."""

import time

import numpy as np
import pytest

from drivers.stage import CommandRejected, DeviceAlarm, Disconnected, LimitViolation, MotionIncomplete, NotHomedError, ReplyTimeout, Stage
from drivers.stage.grbl import GrblStage
from fakes.grbl_sim import GrblSimulator

FAST = dict(max_rate_mm_min=(60000.0,) * 3, acceleration_mm_s2=(20000.0,) * 3)
SLOW = dict(max_rate_mm_min=(1200.0,) * 3, acceleration_mm_s2=(500.0,) * 3)


@pytest.fixture
def sim():
    with GrblSimulator(**FAST) as simulator:
        yield simulator


@pytest.fixture
def stage(sim):
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0) as driver:
        driver.home()
        yield driver


def motion_lines(sim):
    return [line for line in sim.lines if line.startswith("G")]


def test_home_then_absolute_and_relative_moves_read_back(stage, sim):
    assert isinstance(stage, Stage)
    assert stage.position().tolist() == [0.0, 0.0, 0.0]
    reached = stage.move_to([-120.0, -35.5, -7.25])
    np.testing.assert_allclose(reached, [-120.0, -35.5, -7.25], atol=1e-3)
    np.testing.assert_allclose(sim.position, [-120.0, -35.5, -7.25])
    stage.move_by([20.0, 0.5, -2.75])
    np.testing.assert_allclose(stage.position(), [-100.0, -35.0, -10.0], atol=1e-3)
    # The relative move went out as an absolute target, so a resend could not move twice.
    assert motion_lines(sim)[-1] == "G90 G1 X-100.0000 Y-35.0000 Z-10.0000 F60000.0"
    status = stage.status()
    assert status.idle and status.homed and status.alarm is None


def test_settings_set_the_soft_limits_and_a_violation_sends_no_motion(sim, stage):
    assert [(a.minimum_mm, a.maximum_mm) for a in stage.limits] == [(-300.0, 0.0)] * 3
    sent_before = bytes(sim.received)
    with pytest.raises(LimitViolation, match=r"target Y=-300.500 mm is outside the soft limits \[-300, 0\] mm of axis Y"):
        stage.move_to([-10.0, -300.5, -1.0])
    with pytest.raises(LimitViolation, match=r"target X=5.000 mm"):
        stage.move_by([5.0, 0.0, 0.0])
    assert bytes(sim.received) == sent_before + b"?"  # move_by read the position, nothing more
    assert motion_lines(sim) == []


def test_motion_before_homing_is_refused_without_sending_a_move():
    with GrblSimulator(**FAST) as sim, GrblStage(sim.port, reply_timeout_s=0.5) as stage:
        assert not stage.status().homed
        with pytest.raises(NotHomedError, match="not homed"):
            stage.move_to([-1.0, -1.0, -1.0])
        assert motion_lines(sim) == []


def test_stop_mid_move_decelerates_and_keeps_the_position():
    with GrblSimulator(**SLOW) as sim, GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0) as stage:
        stage.home()
        stage.move_to([-200.0, 0.0, 0.0], wait=False)
        deadline = time.monotonic() + 2.0
        while sim.state != "Run" and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.1)
        stage.stop()
        status = stage.status()
        assert status.state == "Idle" and status.homed and status.alarm is None
        stopped_at = status.position_mm[0]
        assert -200.0 < stopped_at < 0.0
        assert sim.segment is None and sim.queue == []
        np.testing.assert_allclose(stage.position(), status.position_mm)


def test_an_alarm_mid_move_is_raised_with_its_code_and_the_stage_is_stopped(sim, stage):
    sim.inject("alarm_mid_move", code=1, at=0.3)
    with pytest.raises(DeviceAlarm, match="alarm 1: Hard limit triggered") as raised:
        stage.move_to([-250.0, 0.0, 0.0])
    assert raised.value.code == 1 and "The machine position is lost: check the axis, clear the alarm, then home." in str(raised.value)
    assert sim.state == "Alarm" and sim.segment is None
    assert -250.0 < sim.position[0] < 0.0
    # After "Reset to continue" GRBL answers nothing, not even '?': the driver raised the alarm at
    # once instead of timing out, and its stop resets GRBL without clearing the lock or the cause.
    started = time.monotonic()
    stage.stop()
    assert time.monotonic() - started < 0.5 and "feed hold" not in sim.realtime
    status = stage.status()
    assert status.state == "Alarm" and not status.homed and "alarm 1: Hard limit triggered" in status.alarm
    assert not [line for line in sim.lines if line.startswith("$X")]
    with pytest.raises(NotHomedError):
        stage.move_to([-1.0, 0.0, 0.0])


def test_a_failed_homing_stays_locked_until_cleared_explicitly(sim):
    with GrblStage(sim.port, reply_timeout_s=0.5) as stage:
        sim.inject("homing_fail", code=9)
        with pytest.raises(DeviceAlarm, match=r"alarm 9: Homing fail. Could not find limit switch"):
            stage.home()
        assert "$X" not in sim.lines
        assert sim.state == "Alarm"
        stage.clear_alarm()
        assert sim.lines[-1] == "$X" and sim.state == "Idle"
        with pytest.raises(NotHomedError):
            stage.move_to([-1.0, 0.0, 0.0])


@pytest.mark.parametrize("faults", [["no_reply"], ["no_reply", "garbage"]])
def test_a_silent_or_babbling_device_times_out(sim, stage, faults):
    for fault in faults:
        sim.inject(fault)
    started = time.monotonic()
    with pytest.raises(ReplyTimeout, match="no reply in time"):
        stage.position()
    assert time.monotonic() - started < 0.5 + 0.3


def test_slow_replies_within_the_timeout_work_and_beyond_it_fail(sim, stage):
    sim.inject("slow_replies", delay_s=0.2)
    np.testing.assert_allclose(stage.position(), [0.0, 0.0, 0.0])
    sim.inject("slow_replies", delay_s=1.0)
    with pytest.raises(ReplyTimeout):
        stage.position()


def test_a_disconnect_mid_move_is_reported(sim, stage):
    sim.inject("disconnect_mid_move", at=0.3)
    with pytest.raises(Disconnected, match="check the cable and power"):
        stage.move_to([-250.0, -250.0, 0.0])


def test_a_missed_target_is_reported_with_the_read_back(sim, stage):
    sim.inject("miss_target", offset_mm=(0.0, 0.02, 0.0))
    with pytest.raises(MotionIncomplete, match=r"0.0200 mm from the target"):
        stage.move_to([-10.0, -10.0, -10.0])


def test_a_stalled_move_times_out_after_its_computed_time_and_is_stopped(sim, stage):
    sim.inject("stall")
    started = time.monotonic()
    with pytest.raises(ReplyTimeout, match=r"did not finish within 1.0 s; the stage was stopped"):
        stage.move_to([-1.0, 0.0, 0.0])
    # 1 mm at these rates takes about 14 ms: the timeout is 1.5x that plus a 1 s margin,
    # then the feed hold gets its own bounded wait (0.5 s margin) before the reset.
    assert 0.9 < time.monotonic() - started < 2.0
    assert sim.segment is None and sim.state == "Alarm"  # reset of a stalled (running) axis


def test_a_rejected_command_carries_grbl_code_and_text(sim, stage):
    with pytest.raises(CommandRejected, match="error 20: Unsupported or invalid g-code"):
        stage._command(b"G2 X1\n")


def test_every_axis_arrives_from_the_approach_side_so_backlash_never_enters(stage, sim):
    from drivers.stage import Approach

    stage.approach = Approach(side=1, overshoot_mm=1.0)
    stage.move_to([-100.0, -50.0, -20.0])  # from home at 0: every axis moves down, so goes 1 mm further first
    stage.move_to([-90.0, -60.0, -20.0])  # X up: direct; Y down: overshoot; Z still
    stage.move_to([-90.0, -60.0, -20.0])  # already there: the target again, no overshoot
    targets = [line.split(" F")[0] for line in motion_lines(sim)]
    assert targets == [
        "G90 G1 X-101.0000 Y-51.0000 Z-21.0000",
        "G90 G1 X-100.0000 Y-50.0000 Z-20.0000",
        "G90 G1 X-90.0000 Y-61.0000 Z-20.0000",
        "G90 G1 X-90.0000 Y-60.0000 Z-20.0000",
        "G90 G1 X-90.0000 Y-60.0000 Z-20.0000",
    ]
    np.testing.assert_allclose(stage.position(), [-90.0, -60.0, -20.0], atol=1e-3)
    # A target on the minimum cannot be reached from below: refused before anything is sent.
    with pytest.raises(LimitViolation, match="at the minimum soft limit and cannot be approached from the positive side"):
        stage.move_to([-90.0, stage.limits[1].minimum_mm, -20.0])
    assert len(motion_lines(sim)) == 5


def test_a_port_another_program_holds_is_refused_as_in_use_and_nothing_is_sent(stage, sim):
    from drivers.stage import PortInUse

    sent = len(sim.lines), len(sim.realtime)
    with pytest.raises(PortInUse, match="is in use by another program"):
        GrblStage(sim.port, reply_timeout_s=0.5)
    assert (len(sim.lines), len(sim.realtime)) == sent  # the first connection's controller saw nothing of the second
    assert stage.position().tolist() == [0.0, 0.0, 0.0]


def test_homed_means_a_homing_cycle_finished_never_merely_unlocked(sim, tmp_path):
    marker = tmp_path / "state" / "grbl.homed"
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as first:
        assert not first.status().homed  # connected, not homed: no move is allowed
        with pytest.raises(NotHomedError):
            first.move_to([-10.0, -10.0, -10.0])
        first.home()
        assert first.status().homed and marker.exists()
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as second:
        assert second.status().homed  # the same controller session, homed by the first connection
        second.clear_alarm()  # $X: an unlock is not a homing
        assert not second.status().homed and not marker.exists()
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as third:
        status = third.status()
        assert status.idle and not status.homed  # idle after an unlock, and still not homed


def test_an_alarms_cause_outlives_the_command_that_saw_it_until_the_user_clears_it(sim, tmp_path):
    marker = tmp_path / "state" / "grbl.homed"
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as first:
        first.home()
        sim.inject("alarm_mid_move", code=1, at=0.3)
        with pytest.raises(DeviceAlarm, match="alarm 1: Hard limit"):
            first.move_to([-200.0, -10.0, -10.0])
    for _ in range(2):  # each later command resets GRBL on connecting; the lock and its cause stay
        with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as later:
            status = later.status()
            assert status.state == "Alarm" and not status.homed
            assert status.alarm.startswith("GRBL alarm 1: Hard limit triggered") and "before this command" in status.alarm
            assert later.warnings[0].startswith("GRBL is still locked by an earlier GRBL alarm 1")
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as user:
        user.clear_alarm()  # what 'rig stage unlock' does, when the user has checked the axis
    with GrblStage(sim.port, reply_timeout_s=0.5, settle_s=0.0, homed_marker=marker) as after:
        assert after.status().alarm is None and after.warnings == [] and not marker.with_suffix(".alarm").exists()


def test_config_limits_beyond_the_controllers_own_are_warned_of_on_connect():
    from drivers.stage import AxisLimits

    with GrblSimulator(max_travel_mm=(300.0, 300.0, 100.0), soft_limits=False, **FAST) as simulator:
        limits = [AxisLimits("X", -300.0, 0.0), AxisLimits("Y", -300.0, 0.0), AxisLimits("Z", -150.0, 0.0)]
        with GrblStage(simulator.port, limits=limits, reply_timeout_s=0.5) as stage:
            assert len(stage.warnings) == 2
            assert stage.warnings[0].startswith("GRBL: the config lets Z travel over [-150, 0] mm, beyond the controller's own [-100, 0]")
            assert stage.warnings[1] == "GRBL: its own soft limits are off ($20=0); only the config's limits guard the travel"
    with GrblSimulator(**FAST) as simulator, GrblStage(simulator.port, reply_timeout_s=0.5) as stage:
        assert stage.warnings == []  # GRBL's own travel, its soft limits on


def test_connecting_to_a_moving_controller_holds_it_instead_of_resetting_it_into_alarm_3():
    with GrblSimulator(**SLOW) as simulator:
        first = GrblStage(simulator.port, reply_timeout_s=0.5, settle_s=0.0)
        first.home()
        first.move_to([-200.0, 0.0, 0.0], wait=False)
        deadline = time.monotonic() + 5.0
        while first.position()[0] > -1.0:  # under way, so a hold keeps a position between start and target
            assert time.monotonic() < deadline, "the move never started"
        first.close()  # the command that started the move is gone; the controller still moves
        assert simulator.segment is not None
        with GrblStage(simulator.port, reply_timeout_s=0.5, settle_s=0.0) as second:
            assert (
                second.found_moving.startswith("GRBL was moving (Run at [") and "held with a feed hold, then reset" in second.found_moving
            )
            assert second.warnings[0] == second.found_moving
            assert simulator.realtime[-2:] == ["feed hold", "soft reset"]  # held before the reset
            status = second.status()
            assert status.state == "Idle" and status.alarm is None  # no alarm 3: the position was kept
            assert -200.0 < status.position_mm[0] < 0.0


class _OtherDevice:
    """A pseudo-terminal with something else behind it: silent, or answering every write
    with ``reply`` (a 3-D printer's Marlin, say), until closed."""

    def __init__(self, reply: bytes) -> None:
        import os
        import threading

        self._master, slave = os.openpty()
        self.port = os.ttyname(slave)
        self._slave = slave
        self._reply = reply
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._answer, daemon=True)
        self._thread.start()

    def _answer(self) -> None:
        import os
        import select

        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], 0.05)
            if readable:
                try:
                    os.read(self._master, 1024)
                    if self._reply:
                        os.write(self._master, self._reply)
                except OSError:
                    return

    def close(self) -> None:
        import os

        self._stop.set()
        self._thread.join(timeout=5.0)
        os.close(self._master)
        os.close(self._slave)


@pytest.mark.parametrize(
    ("reply", "came"),
    [(b"", "and nothing came back"), (b"echo:Marlin 2.1.2\r\nok\r\n", "bytes came back (b'echo:Marlin 2.1.2\\nok\\n")],
)
def test_a_port_without_grbl_says_what_was_expected_what_came_and_why(reply, came):
    device = _OtherDevice(reply)
    try:
        with pytest.raises(ReplyTimeout) as refused:
            GrblStage(device.port, reply_timeout_s=0.3)
    finally:
        device.close()
    said = str(refused.value)
    assert said.startswith(f"GRBL on {device.port}: no GRBL welcome (a line starting 'Grbl ') within 0.3 s of a soft reset at 115200 baud")
    assert came in said and "likely the wrong port" in said and "[stage] baud_rate" in said, said
