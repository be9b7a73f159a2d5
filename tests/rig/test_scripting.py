"""The two shipped examples, run as a user runs them, and the script checks."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rig.cli import app
from rig.records import SessionDirectory

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
runner = CliRunner()


def test_the_example_script_runs_and_its_groups_calibrate(tmp_path, small_rig_config):
    out = tmp_path / "scripted"
    result = runner.invoke(
        app, ["run", str(EXAMPLES / "selfcal_script.toml"), "--out", str(out), "--config", str(small_rig_config), "--dry-run"]
    )
    assert result.exit_code == 0, result.output
    assert "script steps" in result.stderr and "14/14" in result.stderr  # 10 steps and a repeat of 2 x 2
    records = SessionDirectory(out).frames()
    # A reference grab, six groups of three, then two grabs from the repeat.
    assert len(records) == 1 + 18 + 2
    assert [r.role for r in records[:2]] == ["extra", "base"] and records[-1].role == "extra"
    assert records[-1].readback_mm[0] - records[-2].readback_mm[0] == 5.0
    data = json.loads((out / "session.json").read_text())
    assert data["status"] == "complete" and data["script"]["name"] == "six oblique groups"
    result = runner.invoke(app, ["calibrate", str(out), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["frames_used"] == 18 and abs(report["fu"] - 640.0) < 0.64


def test_the_python_example_runs_as_a_program(tmp_path, small_rig_config):
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "python_session.py"), "--out", str(tmp_path / "py"), "--config", str(small_rig_config)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert result.returncode == 0, result.stderr
    assert "from 18 frames" in result.stdout
    fu = float(result.stdout.split("fu=")[1].split()[0])
    assert abs(fu - 640.0) < 0.64


def test_a_bad_script_is_one_line_naming_the_step(tmp_path):
    script = tmp_path / "bad.toml"
    script.write_text('[[steps]]\ntype = "teleport"\n')
    result = runner.invoke(app, ["run", str(script), "--out", str(tmp_path / "s"), "--dry-run"])
    assert result.exit_code == 1
    assert "steps.0" in result.output and "step types: home, move_to" in result.output
    assert not (tmp_path / "s").exists()
    script.write_text('[[steps]]\ntype = "selfcal_group"\nbase_mm = [-150, -150, -150]\nmoves_mm = [[100, 0, 0], [80, 10, 0]]\n')
    result = runner.invoke(app, ["run", str(script), "--out", str(tmp_path / "s"), "--dry-run"])
    assert result.exit_code == 1 and "moves of its frames are 7.13 degrees apart, not orthogonal" in result.output, result.output
    assert not (tmp_path / "s").exists()


def test_a_script_moving_outside_the_limits_is_refused_before_anything_moves(tmp_path, small_rig_config):
    script = tmp_path / "far.toml"
    script.write_text(
        '[[steps]]\ntype = "home"\n[[steps]]\ntype = "move_to"\nposition_mm = [-10.0, -10.0, -10.0]\n'
        '[[steps]]\ntype = "grab"\n[[steps]]\ntype = "repeat"\ncount = 3\n[[steps.steps]]\ntype = "move_by"\ndelta_mm = [4.0, 0.0, 0.0]\n'
    )
    out = tmp_path / "far"
    result = runner.invoke(app, ["run", str(script), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1, result.output
    assert "step 4 (repeat), repetition 3: step 1 (move_by): X=2.000 mm is outside the soft limits [-300, 0] mm" in result.output
    assert not out.exists()  # refused before the session was created


def test_a_move_only_known_at_run_time_fails_with_the_stage_stopped_and_frames_kept(tmp_path, small_rig_config):
    script = tmp_path / "far.toml"  # after homing the position is the controller's to say
    script.write_text('[[steps]]\ntype = "home"\n[[steps]]\ntype = "grab"\n[[steps]]\ntype = "move_by"\ndelta_mm = [50.0, 0.0, 0.0]\n')
    out = tmp_path / "far"
    result = runner.invoke(app, ["run", str(script), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1 and "outside the soft limits" in result.output
    data = json.loads((out / "session.json").read_text())
    assert data["status"] == "failed" and "LimitViolation" in data["reason"] and "the stage was stopped" in data["reason"]
    assert len(SessionDirectory(out).frames()) == 1


def test_a_python_group_reaching_outside_the_limits_moves_nothing(tmp_path, small_rig_config):
    from drivers.stage import LimitViolation
    from rig.config import load_config
    from rig.scripting import Session

    out = tmp_path / "group"
    with (
        pytest.raises(LimitViolation, match="outside the soft limits"),
        Session(out, load_config(small_rig_config), dry_run=True) as session,
    ):
        session.home()
        before = session.rig.stage.position()
        try:
            session.selfcal_group([-150.0, -150.0, -150.0], [[100.0, 0.0, 0.0], [0.0, 200.0, 0.0]])  # Y would reach +50
        finally:
            assert np.allclose(session.rig.stage.position(), before)  # not even the base was visited
    assert SessionDirectory(out).read().status == "failed" and SessionDirectory(out).frames() == []
