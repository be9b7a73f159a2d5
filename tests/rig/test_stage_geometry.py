"""A rendered dry run on a stage that is not square: the calibration is off by far more than
its noise, the budget covers it, and stating the stage's true geometry brings it back."""

import json

import numpy as np
from typer.testing import CliRunner

from fakes.world import StageImperfection, WorldCamera, default_world
from rig.cli import app
from rig.storage import write_model_atomic

runner = CliRunner()
NAMES = ("fu", "fv", "skew", "u0", "v0")


def test_a_crooked_stage_is_covered_by_the_budget_and_corrected_by_its_geometry(tmp_path):
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    world.stage = StageImperfection(squareness_deg=(0.08, 0.0, 0.05), scale_error_percent=(0.0, 0.0, 0.08))
    write_model_atomic(tmp_path / "world.json", world)
    config = tmp_path / "rig.toml"
    config.write_text(f'[fake]\nworld = "{tmp_path / "world.json"}"\n\n[plan]\ngroups = 6\n')
    plan, out = tmp_path / "plan.json", tmp_path / "s"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "2"]).exit_code == 0
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run"])
    assert result.exit_code == 0, result.output
    truth = {n: getattr(world.camera, n) for n in NAMES}

    result = runner.invoke(app, ["calibrate", str(out), "--json"])
    assert result.exit_code == 0, result.output
    told_ideal = json.loads(result.stdout)
    errors = {n: told_ideal[n] - truth[n] for n in NAMES}
    assert max(abs(errors[n]) / told_ideal["std_statistical"][n] for n in NAMES) > 20  # the noise's 1-sigma would lie ...
    assert all(abs(errors[n]) < 3 * told_ideal["budget"]["total"][n] for n in NAMES)  # ... the total does not

    measured = tmp_path / "measured.toml"
    measured.write_text(
        "[stage.geometry]\nsquareness_deg = [0.08, 0.0, 0.05]\nscale_error_percent = [0.0, 0.0, 0.08]\n"
        "squareness_sigma_deg = [0.005, 0.005, 0.005]\nscale_sigma_percent = [0.005, 0.005, 0.005]\n"
    )
    result = runner.invoke(app, ["calibrate", str(out), "--config", str(measured), "--json"])
    assert result.exit_code == 0, result.output
    told_truth = json.loads(result.stdout)
    corrected = {n: told_truth[n] - truth[n] for n in NAMES}
    assert all(abs(corrected[n]) < 0.2 * max(abs(errors[m]) for m in NAMES) for n in NAMES), (errors, corrected)
    assert np.all([abs(corrected[n]) < 3 * told_truth["budget"]["total"][n] for n in NAMES])
    # The advice to measure the stage is given while its geometry is the defaults' unknown one,
    # and not repeated once a measured one is in use.
    advice = "measure the stage's squareness and scale (rig stage check-geometry)"
    assert advice in " ".join(runner.invoke(app, ["calibrate", str(out)]).stdout.split())
    result = runner.invoke(app, ["calibrate", str(out), "--config", str(measured)])
    said = " ".join(result.stdout.split())
    assert result.exit_code == 0 and advice not in said, said


def test_a_session_with_a_stale_frame_calibrates_with_that_frame_named(small_rig_config, tmp_path):
    config = tmp_path / "stale.toml"
    config.write_text(
        small_rig_config.read_text().replace("groups = 6", "groups = 7") + '\n[camera]\ndriver = "fake"\nrepeat_grabs = [5]\n'
    )
    plan, out = tmp_path / "plan.json", tmp_path / "s"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "1"]).exit_code == 0
    assert runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run"]).exit_code == 0
    result = runner.invoke(app, ["calibrate", str(out), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["rejected"]["frame 5"].startswith("shows no motion relative to frame 4 although the stage moved")
    assert report["frames_used"] >= 18 and abs(report["fu"] - 640.0) < 0.5
