"""`rig sim start`: the fake rig as a machine that stays on. Commands run as a user types
them; the served simulator is a real background process with the stage on a pty."""

from __future__ import annotations

import ast

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from rig.cli import app
from rig.records import SessionDirectory

runner = CliRunner()


@pytest.fixture
def state(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    yield tmp_path
    runner.invoke(app, ["sim", "stop"])  # never leave a simulator behind


def rig(*arguments: str) -> str:
    result = runner.invoke(app, list(arguments))
    assert result.exit_code == 0, result.output
    return result.output


def test_a_served_simulator_keeps_its_state_between_commands(state, small_rig_config):
    config = str(small_rig_config)
    assert "simulator running: fake-grbl on /dev/" in rig("sim", "start", "--config", config)
    refused = runner.invoke(app, ["sim", "start", "--config", config])
    assert refused.exit_code == 1 and "a simulator already runs" in refused.output
    assert "Alarm, not homed" in rig("stage", "position", "--config", config)  # it boots as GRBL does
    rig("stage", "home", "--config", config)
    assert "Idle, homed" in rig("stage", "position", "--config", config)  # homed in the last command: still homed
    rig("stage", "move", "-100", "-120", "-140", "--config", config)
    assert rig("stage", "position", "--config", config).startswith("[-100.0, -120.0, -140.0] mm, Idle, homed")
    rig("camera", "snap", "--out", str(state / "a.png"), "--config", config)
    rig("stage", "move", "-150", "-120", "-140", "--config", config)
    rig("camera", "snap", "--out", str(state / "b.png"), "--config", config)
    a, b = (cv2.imread(str(state / name), cv2.IMREAD_GRAYSCALE).astype(float) for name in ("a.png", "b.png"))
    assert np.abs(a - b).mean() > 5.0  # the camera sees where the served stage was moved
    plan = state / "plan.json"
    rig("plan", "selfcal", "--out", str(plan), "--config", config, "--groups", "5")
    rig("acquire", str(plan), "--out", str(state / "s1"), "--config", config, "--dry-run")
    records = SessionDirectory(state / "s1").frames()
    assert len(records) == 15 and records[-1].readback_mm == [pytest.approx(v) for v in records[-1].commanded_mm]
    where = ast.literal_eval(rig("stage", "position", "--config", config).split(" mm")[0])
    assert where == pytest.approx(records[-1].readback_mm, abs=1e-3)  # the acquisition left it there
    assert "simulator stopped" in rig("sim", "stop")
    assert "no simulator running" in rig("sim", "status")
    assert "Alarm, not homed" in rig("stage", "position", "--config", config)  # a fresh simulator for this command


def test_a_stage_on_an_in_process_bus_cannot_be_served(state):
    config = state / "cia.toml"
    config.write_text(
        '[stage]\ndriver = "cia402"\ncan_channel = "can0"\n'
        '[[stage.axes]]\nname = "x"\nnode_id = 1\nunits_per_mm = 1000.0\nminimum_mm = 0.0\nmaximum_mm = 100.0\n'
    )
    result = runner.invoke(app, ["sim", "start", "--config", str(config)])
    assert result.exit_code == 1 and "rig sim serves GRBL and Zaber stages" in result.output


@pytest.mark.genicam
def test_a_served_simulator_serves_the_configured_genicam_camera(state, small_rig_config):
    # A GRBL gantry and a GenICam camera, rehearsed on one machine that stays on: the real
    # GenICam driver talks GigE Vision to the served camera, which sees where the served stage is.
    config = state / "rig-genicam.toml"
    axes = "".join(f'\n[[stage.axes]]\nname = "{a}"\nminimum_mm = -300.0\nmaximum_mm = 0.0\n' for a in "XYZ")
    config.write_text(
        small_rig_config.read_text()
        + f'\n[stage]\ndriver = "grbl"\nport = "/dev/ttyUSB0"\nsettle_s = 0.0\n{axes}'
        + '\n[camera]\ndriver = "genicam"\nserial = "23456789"\n'
    )
    assert "simulator running: grbl on /dev/" in rig("sim", "start", "--config", str(config))
    rig("stage", "home", "--dry-run", "--config", str(config))
    rig("stage", "move", "-100", "-120", "-140", "--dry-run", "--config", str(config))
    rig("camera", "snap", "--dry-run", "--out", str(state / "a.png"), "--config", str(config))
    rig("stage", "move", "-150", "-120", "-140", "--dry-run", "--config", str(config))
    rig("camera", "snap", "--dry-run", "--out", str(state / "b.png"), "--config", str(config))
    a, b = (cv2.imread(str(state / name), cv2.IMREAD_GRAYSCALE).astype(float) for name in ("a.png", "b.png"))
    assert np.abs(a - b).mean() > 5.0  # the served camera sees where the served stage was moved
    plan = state / "plan.json"
    rig("plan", "selfcal", "--out", str(plan), "--config", str(config), "--groups", "5")
    rig("acquire", str(plan), "--out", str(state / "s1"), "--config", str(config), "--dry-run")
    directory = SessionDirectory(state / "s1")
    assert directory.read().status == "complete"
    assert {f.camera_id for f in directory.frames()} == {"genicam-23456789"}
    assert "simulator stopped" in rig("sim", "stop")
