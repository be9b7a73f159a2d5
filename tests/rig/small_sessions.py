"""A small fake rig's session calibrated as a user runs it: a 640x512 camera in a world of the
test's choosing, six groups planned, acquired with --dry-run and calibrated by the CLI."""

import json

from typer.testing import CliRunner

from fakes.world import World
from rig.cli import app
from rig.storage import write_model_atomic

runner = CliRunner()


def calibrated_session(tmp_path, world: World, extra_config: str = "") -> tuple[str, dict, object]:
    """(what rig calibrate printed, whitespace normalised; calibration.json; the session)."""
    out = acquired_session(tmp_path, world, extra_config)
    result = runner.invoke(app, ["calibrate", str(out)])
    assert result.exit_code == 0, result.output
    return " ".join(result.stdout.split()), json.loads((out / "calibration.json").read_text()), out


def acquired_session(tmp_path, world: World, extra_config: str = ""):
    """The session folder, planned and acquired with --dry-run, not yet calibrated."""
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    write_model_atomic(tmp_path / "world.json", world)
    config = tmp_path / "rig.toml"
    config.write_text(f'[fake]\nworld = "{tmp_path / "world.json"}"\n\n[plan]\ngroups = 6\n{extra_config}')
    plan, out = tmp_path / "plan.json", tmp_path / "session"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "2"]).exit_code == 0
    assert runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run"]).exit_code == 0
    return out
