"""The device registry: every stage kind opens through the same code path, dry-run included,
and its config section is the model of its driver."""

import re
import typing
from pathlib import Path

import numpy as np
import pytest

from drivers.stage import LimitViolation, ReplyTimeout, Stage, StageBase
from rig.config import RigConfig, load_config
from rig.devices import CAMERA_KINDS, STAGE_KINDS, CameraConfig, StageConfig
from rig.hardware import open_rig
from rig.plan import plan_selfcal


def union_members(annotated) -> set[type]:
    union = typing.get_args(annotated)[0]
    return set(typing.get_args(union))


def test_the_config_unions_are_exactly_the_registered_kinds():
    assert union_members(StageConfig) == {kind.config for kind in STAGE_KINDS.values()}
    assert union_members(CameraConfig) == {kind.config for kind in CAMERA_KINDS.values()}
    for name, kind in {**STAGE_KINDS, **CAMERA_KINDS}.items():
        assert typing.get_args(kind.config.model_fields["driver"].annotation) == (name,)


AXES = [{"name": "x", "minimum_mm": 0.0, "maximum_mm": 120.0}, {"name": "y", "minimum_mm": 0.0, "maximum_mm": 120.0}]
STAGES = {
    "fake-grbl": {"driver": "fake-grbl"},
    "grbl": {"driver": "grbl", "port": "/dev/does-not-exist"},
    "zaber": {
        "driver": "zaber",
        "port": "/dev/does-not-exist",
        "axes": [{**a, "device": i + 1, "units_per_mm": 1000.0} for i, a in enumerate(AXES)],
    },
    "cia402": {
        "driver": "cia402",
        "can_channel": "can-does-not-exist",
        "axes": [{**a, "node_id": i + 1, "units_per_mm": 1000.0} for i, a in enumerate(AXES)],
    },
}


@pytest.mark.parametrize("driver", sorted(STAGES))
def test_every_stage_kind_dry_runs_its_real_driver_on_its_simulator(driver):
    config = RigConfig.model_validate({"stage": STAGES[driver], "fake": {"stage_speed_mm_s": 500.0}})
    with open_rig(config, dry_run=True) as rig:
        assert isinstance(rig.stage, Stage) and isinstance(rig.stage, StageBase)
        assert type(rig.stage).__module__ == f"drivers.stage.{driver.removeprefix('fake-')}"
        rig.stage.home()
        low = [a.minimum_mm for a in rig.stage.limits]
        target = np.array(low) + 10.0
        np.testing.assert_allclose(rig.stage.move_to(target), target, atol=rig.stage.tolerance_mm)
        np.testing.assert_allclose(rig.stage.move_by(np.full(len(target), 5.0)), target + 5.0, atol=rig.stage.tolerance_mm)
        before = rig.stage.position()
        with pytest.raises(LimitViolation, match="outside the soft limits"):
            rig.stage.move_by(np.full(len(target), -100.0))
        np.testing.assert_allclose(rig.stage.position(), before)  # nothing was sent
        assert rig.camera.grab().image.ndim == 2


@pytest.mark.parametrize("driver", ["grbl", "zaber"])
def test_a_real_serial_stage_that_is_absent_is_one_clear_error(driver):
    config = RigConfig.model_validate({"stage": STAGES[driver]})
    with pytest.raises(ConnectionError, match="cannot open /dev/does-not-exist"), open_rig(config):
        pass


def test_stage_errors_are_also_the_builtins_they_are():
    assert issubclass(ReplyTimeout, TimeoutError) and issubclass(LimitViolation, ValueError)


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.mark.parametrize("name", ["rig-grbl.toml", "rig-zaber.toml", "rig-cia402.toml"])
def test_every_example_config_checks_and_plans_on_its_simulator(tmp_path, name):
    config = load_config(EXAMPLES / name)
    assert config.stage.driver == name.removeprefix("rig-").removesuffix(".toml")
    plan = plan_selfcal(config.stage.axes, config.plan, groups=5, seed=0)
    with open_rig(config, dry_run=True) as rig:
        rig.stage.home()
        target = plan.steps()[0].target_mm
        np.testing.assert_allclose(rig.stage.move_to(target), target, atol=rig.stage.tolerance_mm)


def test_the_example_wand_pair_config_checks():
    from typer.testing import CliRunner

    from rig.cli import app

    config = load_config(EXAMPLES / "rig-wand.toml")
    assert config.wand is not None and config.wand.bar_length_mm == 750.6
    assert [camera.source for camera in config.wand.cameras] == [0, 1]
    result = CliRunner().invoke(app, ["config", "check", str(EXAMPLES / "rig-wand.toml")])
    assert result.exit_code == 0 and result.output.strip().endswith("rig-wand.toml: ok"), result.output


def test_the_documented_config_blocks_load(tmp_path):
    blocks = re.findall(r"```toml\n(.*?)```", (DOCS / "config.md").read_text(), re.S)
    assert len(blocks) == 2
    for number, block in enumerate(blocks):
        path = tmp_path / f"block{number}.toml"
        path.write_text(block)
        load_config(path)


def test_a_wand_pair_of_fake_cameras_is_refused_by_config_check(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text('[wand.left]\ndriver = "fake"\n[wand.right]\nsource = 1\n')
    from typer.testing import CliRunner

    from rig.cli import app

    result = CliRunner().invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1
    assert "wand: Value error, " not in result.output
    assert f"{path}: wand: camera 0 is the fake camera; the simulated stereo rig is 'rig wand acquire --dry-run'" in result.output


def test_a_configured_camera_is_used_or_fails_never_silently_replaced_by_the_fake(tmp_path):
    from typer.testing import CliRunner

    from rig.cli import app

    path = tmp_path / "rig.toml"
    path.write_text(f'[camera]\ndriver = "opencv"\nsource = "{tmp_path / "none_%04d.png"}"\n')  # the stage left at the fake
    runner = CliRunner()
    result = runner.invoke(app, ["camera", "snap", "--out", str(tmp_path / "snap.png"), "--config", str(path)])
    assert result.exit_code == 1 and "cannot open camera" in result.output and not (tmp_path / "snap.png").exists()
    result = runner.invoke(app, ["camera", "snap", "--out", str(tmp_path / "snap.png"), "--config", str(path), "--dry-run"])
    assert result.exit_code == 0 and (tmp_path / "snap.png").exists(), result.output  # asked for: the fake


def test_a_camera_command_needs_no_stage(tmp_path):
    from typer.testing import CliRunner

    from rig.cli import app

    path = tmp_path / "rig.toml"  # a stage that is not there, and the fake camera
    path.write_text('[stage]\ndriver = "grbl"\nport = "/dev/no-such-controller"\n\n[camera]\ndriver = "fake"\n')
    result = CliRunner().invoke(app, ["camera", "snap", "--out", str(tmp_path / "snap.png"), "--config", str(path)])
    assert result.exit_code == 0 and (tmp_path / "snap.png").exists(), result.output


def test_negative_positions_are_numbers_and_the_version_is_printed():
    from typer.testing import CliRunner

    from rig.cli import app
    from rig.version import __version__

    runner = CliRunner()
    result = runner.invoke(app, ["stage", "move", "-100", "-100", "-100"])
    # Parsed as a position: the fake rig's fresh simulator is simply not homed.
    assert result.exit_code == 1 and "the stage is not homed" in result.output, result.output
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"activecal {__version__}"


def test_ctrl_c_during_a_manual_move_stops_the_stage_and_exits_130():
    import os
    import signal

    import pytest

    from rig.app.errors import Failure
    from rig.app.stage import with_stage
    from rig.config import RigConfig

    seen = {}

    def move_then_ctrl_c(rig):
        seen["rig"] = rig
        rig.stage.home()
        rig.stage.move_to([-290.0, -290.0, -290.0], wait=False)
        os.kill(os.getpid(), signal.SIGINT)  # the user's Ctrl-C, while the move runs
        rig.stage.wait_idle(30.0)

    with pytest.raises(Failure) as raised:
        with_stage(RigConfig(), move_then_ctrl_c)
    assert raised.value.exit_code == 130
    assert str(raised.value) == "interrupted by SIGINT; the stage was stopped"
    simulator = seen["rig"].simulator
    assert "feed hold" in simulator.realtime and simulator.segment is None
    assert not np.allclose(simulator.position, [-290.0, -290.0, -290.0])  # it stopped short of the target


def test_status_polling_follows_the_config_with_a_sane_default_per_driver():
    from rig.config import RigConfig
    from rig.devices.grbl import GRBL_POLL_INTERVAL_S, FakeGrblStageConfig, GrblStageConfig, _connect
    from rig.hardware import open_rig

    assert GRBL_POLL_INTERVAL_S >= 0.2  # GRBL's interface documentation: at most about 5 status queries a second
    with open_rig(RigConfig(stage=FakeGrblStageConfig(poll_interval_s=0.05)), dry_run=True) as rig:
        assert rig.stage.poll_interval_s == 0.05
    with open_rig(RigConfig(), dry_run=True) as rig:
        assert rig.stage.poll_interval_s == 0.02  # the simulator has no such limit
    from fakes.grbl_sim import GrblSimulator

    with GrblSimulator() as simulator, _connect(GrblStageConfig(driver="grbl", port=simulator.port), simulator.port) as real:
        assert real.poll_interval_s == GRBL_POLL_INTERVAL_S
