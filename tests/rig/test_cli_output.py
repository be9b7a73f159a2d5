"""What the CLI writes where a user reads it from a pipe or a log file: no progress bar's
frames before an error, and a line per finished stage."""

from __future__ import annotations

import json

from tests.rig.test_cli_demo import run_rig


def test_an_acquisition_that_cannot_start_writes_its_error_alone_and_ends_the_session_failed(tmp_path):
    config = tmp_path / "rig.toml"
    axes = "".join(f'\n[[stage.axes]]\nname = "{a}"\nminimum_mm = -300.0\nmaximum_mm = 0.0\n' for a in "XYZ")
    config.write_text(f'[stage]\ndriver = "grbl"\nport = "{tmp_path / "ttyUSB9"}"\n{axes}')
    planned = run_rig("plan", "selfcal", "--out", str(tmp_path / "plan.json"), "--config", str(config))
    assert planned.returncode == 0, planned.stderr
    result = run_rig("acquire", str(tmp_path / "plan.json"), "--out", str(tmp_path / "s"), "--config", str(config))
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: acquisition failed: Disconnected: GRBL: cannot open {tmp_path / 'ttyUSB9'}")
    record = json.loads((tmp_path / "s" / "session.json").read_text())
    assert record["status"] == "failed" and "check the port name" in record["reason"]


def test_a_calibration_in_a_log_file_has_a_line_per_finished_stage(tmp_path):
    from fakes.world import WorldCamera, default_world
    from tests.rig.small_sessions import acquired_session

    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    session = acquired_session(tmp_path, world)
    result = run_rig("calibrate", str(session), "--method", "linear")
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert "refining, to screen the frames (the linear estimate is reported) 1/1" in lines, result.stderr
    assert not [line for line in lines if "0/" in line or "starting" in line]  # no bar's first frame


def test_a_plan_for_another_rig_s_axes_is_refused_with_how_to_make_one(tmp_path):
    from pathlib import Path

    from typer.testing import CliRunner

    from rig.cli import app

    runner = CliRunner()
    zaber = Path(__file__).resolve().parents[2] / "examples" / "rig-zaber.toml"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "plan.json")]).exit_code == 0  # the fake rig's X Y Z
    result = runner.invoke(app, ["acquire", str(tmp_path / "plan.json"), "--out", str(tmp_path / "s"), "--config", str(zaber), "--dry-run"])
    said = " ".join(result.output.split())
    assert result.exit_code == 1 and "the plan is for axes ['X', 'Y', 'Z'], the rig has ['x', 'y', 'z']" in said, said
    assert "differ in case only" in said and "make one for this rig with 'rig plan selfcal --out plan.json --config'" in said
    assert not (tmp_path / "s").exists()  # refused before a session was made
