"""Acquisition sessions as a user runs them: the CLI in a subprocess, Ctrl-C, resume,
faults, and the files a session leaves."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from rig.acquisition.plan import acquire
from rig.cli import app
from rig.config import load_config
from rig.hardware import open_rig
from rig.plan import load_plan
from rig.records import SessionDirectory
from rig.session import create_session

runner = CliRunner()


def rig_command(*arguments):
    return [sys.executable, "-c", "from rig.cli import app; app()", *arguments]


def plan_file(tmp_path, config):
    path = tmp_path / "plan.json"
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(path), "--config", str(config), "--seed", "2"])
    assert result.exit_code == 0, result.output
    return path


def check_complete(out, expected):
    session = SessionDirectory(out)
    records = session.frames()
    assert [r.index for r in records] == list(range(expected))
    for record in records:
        assert hashlib.sha256((out / record.image).read_bytes()).hexdigest() == record.sha256
    assert sorted(p.name for p in (out / "images").iterdir()) == [f"frame_{i:05d}.png" for i in range(expected)]
    assert session.read().status == "complete"


def test_plan_acquire_dry_run_then_calibrate(tmp_path, small_rig_config):
    plan = plan_file(tmp_path, small_rig_config)
    out = tmp_path / "session"
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 0, result.output
    check_complete(out, 18)
    first = json.loads((out / "frames.jsonl").read_text().splitlines()[0])
    assert set(first) >= {"index", "step", "group", "role", "commanded_mm", "readback_mm", "camera_id", "timestamp", "image", "sha256"}
    assert first["commanded_mm"] == pytest.approx(first["readback_mm"], abs=1e-3)
    result = runner.invoke(app, ["calibrate", str(out), "--json", "--out", str(tmp_path / "camera.yaml")])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert abs(report["fu"] - 640.0) < 0.64 and abs(report["u0"] - 319.5) < 1.0
    assert report["frames_used"] == 18 and set(report["std_statistical"]) == set(report["std_total"]) == {
        "fu",
        "fv",
        "skew",
        "u0",
        "v0",
        "k1",
        "k2",
        "p1",
        "p2",
    }
    assert json.loads((out / "calibration.json").read_text())["K"] == report["K"]
    import cv2

    storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    # OpenCV ignores K[0,1], so the export is the refit with skew held at 0, and says what it cost.
    assert storage.getNode("camera_matrix").mat().tolist() == report["zero_skew"]["K"] and report["zero_skew"]["skew"] == 0.0
    assert storage.getNode("distortion_coefficients").mat().shape == (1, 5)
    assert "held at 0 and the model refitted" in result.stderr
    assert "writing the report" in result.stderr and json.loads(result.stdout)  # progress on stderr, stdout stays JSON
    refined = (out / "calibration.json").read_text()
    # rig export writes the calibration the session holds, with the same writer, recalibrating nothing.
    report_page = (out / "report.html").stat().st_mtime_ns
    result = runner.invoke(app, ["export", str(out), "--format", "opencv", "--out", str(tmp_path / "again.yaml")])
    assert result.exit_code == 0 and "held at 0 and the model refitted" in result.stderr, result.output
    assert (tmp_path / "again.yaml").read_bytes() == (tmp_path / "camera.yaml").read_bytes()
    assert (out / "calibration.json").read_text() == refined and (out / "report.html").stat().st_mtime_ns == report_page
    result = runner.invoke(app, ["export", str(out), "--format", "kalibr", "--keep-skew", "--out", str(tmp_path / "k.yaml")])
    assert (
        result.exit_code == 1 and result.output.strip() == "error: kalibr consumers ignore skew, so --keep-skew is only for --export opencv"
    )
    result = runner.invoke(app, ["calibrate", str(out), "--method", "linear", "--json"])
    assert result.exit_code == 0, result.output
    assert (
        json.loads(result.stdout)["method"] == "linear"
        and json.loads((out / "calibration_linear.json").read_text())["std_statistical"] is None
    )
    assert (out / "calibration.json").read_text() == refined  # the linear result lands beside the refined one
    result = runner.invoke(app, ["calibrate", str(out), "--export", "ros"])
    assert result.exit_code == 1 and "give --out FILE too" in result.output
    # The numbers are printed before the report is written: a report that cannot be written
    # fails the command in one line without hiding the calibration it followed.
    shutil.rmtree(out / "report")
    (out / "report").write_text("not a folder")
    (out / "calibration.json").unlink()
    result = runner.invoke(app, ["calibrate", str(out)])
    assert result.exit_code == 1
    assert "Calibration of" in result.stdout and "RMS reprojection" in result.stdout and "report:" not in result.stdout
    assert f"the calibration itself is in {out / 'calibration.json'}" in result.stderr and "Traceback" not in result.output
    assert json.loads((out / "calibration.json").read_text())["K"] == report["K"]


def test_ctrl_c_mid_session_then_resume_gives_every_frame_once(tmp_path, small_rig_config):
    plan = plan_file(tmp_path, small_rig_config)
    out = tmp_path / "session"
    process = subprocess.Popen(
        rig_command("acquire", str(plan), "--out", str(out), "--config", str(small_rig_config), "--dry-run"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    frames = out / "frames.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if frames.exists() and len(frames.read_text().splitlines()) >= 5:
            break
        time.sleep(0.02)
    else:
        process.kill()
        pytest.fail("the acquisition never reached frame 5")
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "--resume" in stderr and "Traceback" not in stderr
    session = SessionDirectory(out)
    assert session.read().status == "interrupted"
    kept = len(session.frames())
    assert 5 <= kept < 18
    result = subprocess.run(
        rig_command("acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    check_complete(out, 18)
    assert "resumed at frame" in (out / "session.log").read_text()


def interrupted_session(tmp_path, config_path, after_frames):
    """A dry-run session stopped by SIGTERM once ``after_frames`` frames are stored."""
    out = tmp_path / "session"
    config = load_config(config_path)
    plan = load_plan(plan_file(tmp_path, config_path), config.stage.axes)
    session = create_session(out, config, plan, dry_run=True)
    with open_rig(config, dry_run=True) as rig:

        def interrupt(done, total, record):
            if done == after_frames:
                os.kill(os.getpid(), signal.SIGTERM)

        assert acquire(session, plan, rig, interrupt) == "interrupted"
    return session, out


def test_resume_refuses_a_damaged_frame_and_a_changed_config(tmp_path, small_rig_config):
    session, out = interrupted_session(tmp_path, small_rig_config, after_frames=3)
    image = out / "images" / "frame_00001.png"
    original = image.read_bytes()
    image.write_bytes(original[:-10])
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1
    assert "frame 1 (images/frame_00001.png) is missing or does not match its sha256" in result.output
    image.write_bytes(original)
    with session.owned():  # a live acquisition of this session (another process, or this one)
        result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
        assert result.exit_code == 1 and "is being acquired by process " in result.output, result.output
    lines = session.frames_jsonl.read_text().splitlines()
    session.frames_jsonl.write_text("\n".join([lines[0], lines[1], lines[1], lines[2]]) + "\n")  # a duplicated record
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "once each in order (duplicated: [1], missing: none)" in result.output, result.output
    session.frames_jsonl.write_text("\n".join([lines[0], lines[2]]) + "\n")  # a lost record: its image would be overwritten
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "missing: [1]" in result.output, result.output
    session.frames_jsonl.write_text("")  # records gone, images kept
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "holds 3 image(s) no record names" in result.output, result.output
    assert image.read_bytes() == original  # nothing was overwritten
    session.frames_jsonl.write_text("\n".join(lines) + "\n")
    changed = tmp_path / "changed.toml"
    changed.write_text(small_rig_config.read_text() + '\n[camera]\ndriver = "opencv"\nsource = 0\n')
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(changed), "--dry-run"])
    assert result.exit_code == 1 and "differ from those the session started with" in result.output


def acquire_with_fault(tmp_path, config_path, after_frames: int, fault: str, **options):
    """A dry-run acquisition whose GRBL simulator is given ``fault`` once ``after_frames``
    frames are stored: (the final status, the session, the simulator)."""
    config = load_config(config_path)
    plan = load_plan(plan_file(tmp_path, config_path), config.stage.axes)
    session = create_session(tmp_path / "session", config, plan, dry_run=True)
    with open_rig(config, dry_run=True) as rig:

        def strike(done, total, step):
            if done == after_frames:
                rig.simulator.inject(fault, **options)

        status = acquire(session, plan, rig, strike)
    return status, session, rig.simulator


def test_a_stage_fault_ends_the_session_failed_with_every_earlier_frame_kept(tmp_path, small_rig_config):
    status, session, simulator = acquire_with_fault(tmp_path, small_rig_config, 4, "alarm_mid_move", code=1, at=0.5)
    assert status == "failed"
    assert simulator.segment is None and simulator.state == "Alarm"
    data = session.read()
    assert data.status == "failed" and "alarm 1: Hard limit triggered" in (data.reason or "")
    records = session.frames()
    assert [r.index for r in records] == [0, 1, 2, 3]
    for record in records:
        assert hashlib.sha256((session.root / record.image).read_bytes()).hexdigest() == record.sha256


def test_a_malformed_status_report_ends_the_session_failed_with_the_stage_stopped(tmp_path, small_rig_config):
    status, session, simulator = acquire_with_fault(tmp_path, small_rig_config, 2, "lost_coordinate")
    assert status == "failed"
    assert "feed hold" in simulator.realtime and simulator.segment is None  # the stage was stopped
    data = session.read()
    assert data.status == "failed" and data.reason.startswith("MalformedReply: GRBL status field MPos:")
    assert "has 2 coordinates, not 3" in data.reason and [r.index for r in session.frames()] == [0, 1]
    assert "; the stage was stopped; to go on: check the cable, its shielding and the baud rate" in data.reason


def test_a_lost_link_is_reported_as_what_is_known_never_as_stopped(tmp_path, small_rig_config):
    status, session, _ = acquire_with_fault(tmp_path, small_rig_config, 2, "disconnect_mid_move", at=0.3)
    assert status == "failed"
    reason = session.read().reason
    assert (
        reason.startswith("Disconnected: ")
        and "stopping it failed the same way" in reason
        and "the stage may still be moving; to go on: check the cable" in reason
    )
    assert "the stage was stopped" not in reason


def test_an_existing_session_is_never_overwritten(tmp_path, small_rig_config):
    plan = plan_file(tmp_path, small_rig_config)
    out = tmp_path / "session"
    out.mkdir()
    (out / "something").write_text("keep me")
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "exists and is not empty" in result.output
    assert (out / "something").read_text() == "keep me"


def test_acquire_never_homes_a_real_stage_by_itself(tmp_path, small_rig_config, monkeypatch):
    from fakes.grbl_sim import GrblSimulator
    from rig.devices.grbl import GrblStageConfig

    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))  # where the homed marker lives
    with GrblSimulator(max_rate_mm_min=(60000.0,) * 3, acceleration_mm_s2=(20000.0,) * 3) as simulator:
        config = load_config(small_rig_config)
        config = config.model_copy(update={"stage": GrblStageConfig(driver="grbl", port=simulator.port, settle_s=0.0)})
        plan = load_plan(plan_file(tmp_path, small_rig_config), config.stage.axes)
        session = create_session(tmp_path / "session", config, plan, dry_run=False)
        with open_rig(config) as rig:
            assert rig.simulator is None  # the real driver, on a device it does not know is simulated
            assert acquire(session, plan, rig) == "failed"
        assert not [line for line in simulator.lines if line.startswith(("$H", "$X", "G"))]  # neither homed, unlocked nor moved
        data = session.read()
        # GRBL boots into its alarm lock when homing is on: named as such, and left for the user to clear.
        assert data.status == "failed" and data.reason.startswith("StageError: the stage is in alarm (alarm lock")
        assert "then 'rig stage home'" in data.reason and f"resume with 'rig acquire --resume --out {session.root}" in data.reason
        with open_rig(config) as rig:
            rig.stage.clear_alarm()  # the user's 'rig stage unlock'
        with open_rig(config) as rig:
            assert acquire(session, None, rig, resume_with=config) == "failed"
        assert "the stage is not homed; run 'rig stage home'" in session.read().reason  # unlocked is not homed
        assert not [line for line in simulator.lines if line.startswith(("$H", "G"))]
        with open_rig(config) as rig:
            rig.stage.home()  # the user's 'rig stage home'
        with open_rig(config) as rig:
            assert acquire(session, None, rig, resume_with=config) == "complete"  # homed in an earlier command: trusted


def test_a_resume_finds_the_controller_by_what_it_is_not_by_the_port_it_is_on(tmp_path, small_rig_config, monkeypatch):
    from fakes.grbl_sim import GrblSimulator
    from rig.devices.grbl import GrblStageConfig

    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    fast = dict(max_rate_mm_min=(60000.0,) * 3, acceleration_mm_s2=(20000.0,) * 3)

    def on(simulator):
        config = load_config(small_rig_config)
        return config.model_copy(update={"stage": GrblStageConfig(driver="grbl", port=simulator.port, settle_s=0.0)})

    plan = load_plan(plan_file(tmp_path, small_rig_config), load_config(small_rig_config).stage.axes)
    with GrblSimulator(build_info="rig-A", **fast) as first:
        session = create_session(tmp_path / "session", on(first), plan, dry_run=False)
        with open_rig(on(first)) as rig:
            rig.stage.home()

            def unplugged(done, total, step):
                if done == 3:
                    first.inject("disconnect_mid_move", at=0.2)

            assert acquire(session, plan, rig, unplugged) == "failed"
    assert session.read().stage_identity == "GRBL VER:1.1h.20190825:rig-A"
    with GrblSimulator(build_info="rig-B", **fast) as other:  # another controller
        with open_rig(on(other)) as rig:
            rig.stage.home()
            assert acquire(session, None, rig, resume_with=on(other)) == "failed"
        reason = session.read().reason
        assert "the stage controller connected is 'GRBL VER:1.1h.20190825:rig-B', the session started with" in reason
        assert not [line for line in other.lines if line.startswith("G90")]  # nothing moved
    # The same controller again, on whatever pty it gets.
    with GrblSimulator(build_info="rig-A", **fast) as replugged, open_rig(on(replugged)) as rig:
        rig.stage.home()
        assert acquire(session, None, rig, resume_with=on(replugged)) == "complete"


def test_the_hardware_digest_names_the_devices_not_where_they_are_plugged_in():
    from rig.config import RigConfig
    from rig.devices.grbl import GrblStageConfig
    from rig.session import hardware_digest

    first = RigConfig(stage=GrblStageConfig(driver="grbl", port="/dev/ttyUSB0"))
    replugged = RigConfig(stage=GrblStageConfig(driver="grbl", port="/dev/ttyUSB1"))
    other = RigConfig(stage=GrblStageConfig(driver="grbl", port="/dev/ttyUSB0", settle_s=0.5))
    assert hardware_digest(first) == hardware_digest(replugged)
    assert hardware_digest(first) != hardware_digest(other)


def test_a_torn_last_record_is_named_and_repaired_then_the_session_resumes(tmp_path, small_rig_config):
    session, out = interrupted_session(tmp_path, small_rig_config, after_frames=4)
    # A power cut while frame 3 was being stored: its image is there, its record half written.
    lines = session.frames_jsonl.read_text().splitlines()
    session.frames_jsonl.write_text("\n".join(lines[:3]) + "\n" + lines[3][:37])
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "ends in a torn record (line 4" in result.output and "rig session repair" in result.output
    result = runner.invoke(app, ["session", "repair", str(out), "--dry-run"])
    assert result.exit_code == 0 and "would drop the torn last record" in result.output
    assert "would remove images/frame_00003.png" in result.output and (out / "images" / "frame_00003.png").exists()
    assert all(line.startswith("would ") for line in result.output.splitlines()), result.output  # what would be done, only
    result = runner.invoke(app, ["session", "repair", str(out)])
    assert result.exit_code == 0 and "repaired; 3 frames kept" in result.output
    assert not (out / "images" / "frame_00003.png").exists()
    assert runner.invoke(app, ["session", "repair", str(out)]).output.endswith("nothing to repair\n")
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 0, result.output
    check_complete(out, 18)


def test_a_signal_during_start_up_leaves_the_session_interrupted_with_its_reason(tmp_path, small_rig_config, monkeypatch):
    import contextlib

    import rig.acquisition.stage

    real_open_rig = rig.acquisition.stage.open_rig

    @contextlib.contextmanager
    def slow_start(*arguments, **options):  # the user's Ctrl-C while the rig is still being connected
        os.kill(os.getpid(), signal.SIGINT)
        with real_open_rig(*arguments, **options) as opened:
            yield opened

    monkeypatch.setattr(rig.acquisition.stage, "open_rig", slow_start)
    plan, out = plan_file(tmp_path, small_rig_config), tmp_path / "session"
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 130 and "Traceback" not in result.output, result.output
    data = SessionDirectory(out).read()
    resume = f"'rig acquire --resume --out {out} --config {small_rig_config}'"
    assert data.status == "interrupted" and data.reason == f"SIGINT received during start-up; resume with {resume}"


def test_a_dry_run_session_resumes_as_a_dry_run_and_a_real_one_never_as_one(tmp_path, small_rig_config):
    hardware = tmp_path / "hardware.toml"  # the rig's real config: a controller that is not here
    hardware.write_text('[stage]\ndriver = "grbl"\nport = "/dev/no-such-controller"\n\n' + small_rig_config.read_text())
    config = load_config(hardware)
    plan = load_plan(plan_file(tmp_path, hardware), config.stage.axes)
    rehearsal = create_session(tmp_path / "rehearsal", config, plan, dry_run=True)  # stopped before its first frame
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(rehearsal.root), "--config", str(hardware)])
    assert result.exit_code == 0, result.output  # on the simulator, as it began: /dev/no-such-controller is never opened
    check_complete(rehearsal.root, len(plan.steps()))
    real = create_session(tmp_path / "real", config, plan, dry_run=False)
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(real.root), "--config", str(hardware), "--dry-run"])
    assert result.exit_code == 1 and "was acquired with the configured hardware; resume it without --dry-run" in result.output
