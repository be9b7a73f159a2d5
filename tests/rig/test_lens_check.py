"""A lens the model cannot represent is named, not hidden behind a healthy RMS: a wide lens
with an r^6 term, calibrated with k1 k2 p1 p2, biases the focal length many sigma while the
RMS stays near the noise; the residuals' radial pattern gives it away, and the calibration
says so (the report draws it). The same rig with a lens the model holds stays silent."""

import json

import pytest
from typer.testing import CliRunner

from fakes.world import WorldCamera, default_world
from rig.cli import app
from rig.storage import write_model_atomic

runner = CliRunner()


def calibrated(tmp_path, distortion):
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5, distortion=distortion)
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    write_model_atomic(tmp_path / "world.json", world)
    config = tmp_path / "rig.toml"
    config.write_text(f'[fake]\nworld = "{tmp_path / "world.json"}"\n\n[plan]\ngroups = 6\n')
    plan, out = tmp_path / "plan.json", tmp_path / "session"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "2"]).exit_code == 0
    assert runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run"]).exit_code == 0
    result = runner.invoke(app, ["calibrate", str(out)])
    assert result.exit_code == 0, result.output
    return " ".join(result.stdout.split()), json.loads((out / "calibration.json").read_text()), out


@pytest.mark.parametrize(
    ("lens", "distortion", "adequate"),
    [("narrow", (-0.05, 0.01, 0.0, 0.0, 0.0), True), ("wide, with an r^6 term", (-0.28, 0.09, 0.0003, 0.0002, -0.015), False)],
)
def test_the_calibration_says_when_its_lens_model_is_not_enough(tmp_path, lens, distortion, adequate):
    said, result, out = calibrated(tmp_path, distortion)
    assert result["lens_check"]["adequate"] is adequate and result["lens_check"]["dof"] == 8
    warned = "the lens needs more than k1 k2 p1 p2: the residuals' radial component varies with the radius" in said
    assert warned is not adequate, said
    assert (out / "report" / "residual_against_radius.png").exists()
