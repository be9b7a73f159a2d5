"""Stage-driven capture: after each settle GRBL pulses a coolant output (M8) wired to a GenICam
camera's trigger line, and the frame is the one that pulse exposed. End to end on the
simulators: the GRBL simulator's output fires the simulated GigE Vision camera's line."""

from __future__ import annotations

import numpy as np
import pytest

from fakes.grbl_sim import GrblSimulator
from rig.acquisition.plan import acquire
from rig.config import ConfigError, load_config
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.records import SessionDirectory
from rig.session import create_session


def test_grbl_switches_a_coolant_output_once_the_motion_before_it_is_done():
    from drivers.stage.grbl import GrblStage

    changes: list[tuple[str, bool, tuple[float, ...]]] = []
    with GrblSimulator() as simulator, GrblStage(simulator.port, settle_s=0.0) as stage:
        simulator.output_listeners.append(lambda output, on: changes.append((output, on, tuple(simulator.position))))
        stage.home()
        stage.move_to(np.array([-50.0, -60.0, -70.0]))
        stage.pulse_output("M8")
        with pytest.raises(ValueError, match="a trigger output is M7 \\(mist\\) or M8 \\(flood\\)"):
            stage.pulse_output("M3")
    assert [(output, on) for output, on, _ in changes] == [("flood", True), ("flood", False)]
    assert all(np.allclose(position, (-50.0, -60.0, -70.0)) for _, _, position in changes)  # at rest where the move ended


@pytest.mark.genicam
def test_a_dry_run_takes_every_frame_on_the_stage_s_pulse(tmp_path, small_rig_config):
    config_path = tmp_path / "rig.toml"
    config_path.write_text(
        small_rig_config.read_text().replace("[plan]", '[stage]\ntrigger_output = "M8"\n\n[plan]')
        + '\n[camera]\ndriver = "genicam"\nserial = "PULSE1"\ntrigger = "hardware"\n'
    )
    config = load_config(config_path)
    plan = plan_selfcal(config.stage.axes, config.plan, groups=5, seed=2)
    session = create_session(tmp_path / "s", config, plan, dry_run=True)
    with open_rig(config, dry_run=True) as rig:
        rig.stage.home()
        status = acquire(session, plan, rig)
        exposures = rig.camera_simulator.frames_rendered
    records = SessionDirectory(tmp_path / "s").frames()
    assert status == "complete" and len(records) == len(plan.steps())
    assert exposures == len(records)  # one exposure a pulse, none while the stage moved
    assert {r.device.trigger for r in records} == {"hardware"}
    assert len({r.sha256 for r in records}) == len(records)


def test_a_trigger_output_without_a_camera_on_a_line_is_refused(tmp_path):
    config_path = tmp_path / "rig.toml"
    config_path.write_text('[stage]\ntrigger_output = "M8"\n')
    with pytest.raises(ConfigError, match='trigger_output = "M8" pulses a camera\'s trigger line: give \\[camera\\] driver = "genicam"'):
        load_config(config_path)


@pytest.mark.genicam
def test_a_served_simulator_fires_its_camera_on_the_served_stage_s_pulse(tmp_path, small_rig_config):
    # `rig sim start` with this config: the served GRBL's output is wired to the served camera's
    # line, so a rehearsal on the served machine takes its frames on the pulse as on the rig.
    from typer.testing import CliRunner

    from rig.cli import app

    runner = CliRunner()
    config_path = tmp_path / "rig.toml"
    config_path.write_text(
        small_rig_config.read_text().replace("[plan]", '[stage]\ntrigger_output = "M8"\n\n[plan]')
        + '\n[camera]\ndriver = "genicam"\nserial = "PULSE2"\ntrigger = "hardware"\n'
    )
    started = runner.invoke(app, ["sim", "start", "--config", str(config_path)])
    try:
        assert started.exit_code == 0, started.output
        for arguments in (
            ["stage", "home", "--config", str(config_path)],
            ["plan", "selfcal", "--out", str(tmp_path / "plan.json"), "--config", str(config_path), "--groups", "5"],
            ["acquire", str(tmp_path / "plan.json"), "--out", str(tmp_path / "s"), "--config", str(config_path)],
        ):
            result = runner.invoke(app, arguments)
            assert result.exit_code == 0, result.output
    finally:
        runner.invoke(app, ["sim", "stop"])
    records = SessionDirectory(tmp_path / "s").frames()
    assert len(records) == 15 and {r.device.trigger for r in records} == {"hardware"}
    assert len({r.sha256 for r in records}) == len(records)
