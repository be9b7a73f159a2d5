"""`rig stage ...` as a user types them against a GRBL controller on a real pseudo-terminal:
stage commands open the stage alone, and `unlock` only unlocks what is locked."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from rig.cli import app

runner = CliRunner()


@pytest.fixture
def grbl_with_a_camera_unplugged(tmp_path):
    """(config path, simulator): a GRBL controller on a pty, and a GenICam camera in the config
    that is not on any network (a serial no camera has)."""
    from fakes.grbl_sim import GrblSimulator

    with GrblSimulator(max_rate_mm_min=(60000.0,) * 3, acceleration_mm_s2=(20000.0,) * 3) as simulator:
        config = tmp_path / "rig.toml"
        axes = "".join(f'\n[[stage.axes]]\nname = "{a}"\nminimum_mm = -300.0\nmaximum_mm = 0.0\n' for a in "XYZ")
        config.write_text(
            f'[stage]\ndriver = "grbl"\nport = "{simulator.port}"\nsettle_s = 0.0\n{axes}'
            '\n[camera]\ndriver = "genicam"\nserial = "23456789"\nframe_timeout_s = 0.5\n'
        )
        yield config, simulator


def rig(*arguments: str) -> str:
    result = runner.invoke(app, list(arguments))
    assert result.exit_code == 0, result.output
    return result.output


def test_the_stage_is_jogged_with_its_camera_unplugged(grbl_with_a_camera_unplugged):
    config, _ = grbl_with_a_camera_unplugged
    assert "Alarm, not homed" in rig("stage", "position", "--config", str(config))
    rig("stage", "home", "--config", str(config))
    assert rig("stage", "move", "-10", "-20", "-30", "--config", str(config)).startswith("at [-10.0, -20.0, -30.0] mm")
    assert rig("stage", "stop", "--config", str(config)).startswith("stopped: Idle at [-10.0, -20.0, -30.0] mm")


def test_unlock_on_a_healthy_homed_stage_sends_nothing_and_keeps_the_homing(grbl_with_a_camera_unplugged):
    config, simulator = grbl_with_a_camera_unplugged
    rig("stage", "home", "--config", str(config))
    said = rig("stage", "unlock", "--config", str(config))
    assert "no alarm to clear: the stage is Idle, homed; nothing was sent" in said
    assert not [line for line in simulator.lines if line.startswith("$X")]
    assert "Idle, homed" in rig("stage", "position", "--config", str(config))


def test_unlock_in_the_alarm_lock_clears_it_and_says_the_stage_is_not_homed(grbl_with_a_camera_unplugged):
    config, simulator = grbl_with_a_camera_unplugged
    said = rig("stage", "unlock", "--config", str(config))  # GRBL boots locked when homing is on
    assert "alarm cleared (alarm lock" in said and "home the stage before trusting its position" in said
    assert [line for line in simulator.lines if line.startswith("$X")]
    assert "Idle, not homed" in rig("stage", "position", "--config", str(config))


def test_config_check_probe_says_what_answered_without_moving_it(grbl_with_a_camera_unplugged):
    config, simulator = grbl_with_a_camera_unplugged
    result = runner.invoke(app, ["config", "check", str(config), "--probe"])
    said = " ".join(result.output.split())
    assert result.exit_code == 1, said  # the camera is not on any network
    assert f"stage: grbl on {simulator.port}: GRBL VER:1.1" in said and "Alarm, not homed at [-10.0, -10.0, -10.0] mm" in said, said
    assert "camera: genicam (serial 23456789): no answer:" in said, said
    assert not [line for line in simulator.lines if line.startswith(("$H", "$X", "G"))]  # neither homed, unlocked nor moved
