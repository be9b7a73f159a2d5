import json
import shutil
import subprocess
import sys

from typer.testing import CliRunner

from rig.cli import app

runner = CliRunner()


def run_rig(*arguments: str, timeout: float = 180) -> subprocess.CompletedProcess:
    """The installed console script when present, else the same app through python -c."""
    executable = shutil.which("rig")
    command = [executable] if executable else [sys.executable, "-c", "from rig.cli import app; app()"]
    return subprocess.run(command + list(arguments), capture_output=True, text=True, timeout=timeout)


def test_demo_plans_acquires_on_the_fake_rig_and_calibrates_near_the_truth(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--json", "--out", str(out), "--seed", "3"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    for name in ("fu", "fv"):
        assert abs(report[name] - report["truth"][name]) / report["truth"][name] < 1e-3, name
    for name in ("u0", "v0"):
        assert abs(report[name] - report["truth"][name]) < 0.5, name
    assert all(report["std"][name] > 0 for name in ("fu", "fv", "skew", "u0", "v0"))
    assert report["frames_used"] == 24 and report["frames_rejected"] == 0 and report["method"] == "refined"
    assert len(report["K"]) == 3 and report["rms_reprojection_px"] < 0.1
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 24 and (out / "calibration.json").exists()
    assert json.loads((out / "session.json").read_text())["status"] == "complete"


def test_bad_demo_input_gets_one_line_and_a_nonzero_exit():
    result = run_rig("demo", "--groups", "3")
    assert result.returncode == 1
    assert result.stderr.strip() == "error: 3 groups requested; at least 5 are needed (8 or more give steady results)"
    assert "Traceback" not in result.stderr + result.stdout
