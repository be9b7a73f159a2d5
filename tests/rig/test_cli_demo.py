import json
import shutil
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from rig.cli import app

runner = CliRunner()


def run_rig(*arguments: str) -> subprocess.CompletedProcess:
    """The installed console script when present, else the same app through python -c."""
    executable = shutil.which("rig")
    command = [executable] if executable else [sys.executable, "-c", "from rig.cli import app; app()"]
    return subprocess.run(command + list(arguments), capture_output=True, text=True, timeout=120)


def test_demo_prints_estimate_beside_truth_as_a_user_sees_it():
    result = run_rig("demo", "--seed", "1")
    assert result.returncode == 0, result.stderr
    for name in ("fu", "fv", "skew", "u0", "v0"):
        assert name in result.stdout
    assert "1450.000" in result.stdout and "RMS reprojection" in result.stdout


def test_demo_json_is_one_object_whose_refined_estimate_is_near_the_truth():
    result = runner.invoke(app, ["demo", "--json", "--seed", "2"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    for name in ("fu", "fv", "u0", "v0"):
        assert abs(report[name] - report["truth"][name]) < 5 * report["std"][name] + 1e-9, name
        assert report["std"][name] > 0
    assert abs(report["fu"] - report["truth"]["fu"]) / report["truth"]["fu"] < 0.005
    assert len(report["K"]) == 3 and report["method"] == "refined"


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--groups", "3"], "error: 3 orthogonal pairs given, at least 5 are needed: add 2 more independent groups"),
        (["--noise-px", "-1"], "error: --noise-px must be zero or positive, got -1.0"),
    ],
)
def test_bad_demo_input_gets_one_line_and_a_nonzero_exit(arguments, message):
    result = run_rig("demo", *arguments)
    assert result.returncode == 1
    assert result.stderr.strip() == message
    assert "Traceback" not in result.stderr + result.stdout
