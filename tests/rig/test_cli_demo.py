import json
import shutil
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from rig.cli import app

runner = CliRunner()


def run_rig(*arguments: str, timeout: float = 180) -> subprocess.CompletedProcess:
    """The installed console script when present, else the same app through python -c."""
    executable = shutil.which("rig")
    command = [executable] if executable else [sys.executable, "-c", "from rig.cli import app; app()"]
    return subprocess.run(command + list(arguments), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "session"
    result = runner.invoke(app, ["demo", "--json", "--out", str(out), "--seed", "3"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def test_demo_plans_acquires_on_the_fake_rig_and_calibrates_near_the_truth(demo):
    out, report = demo
    for name in ("fu", "fv"):
        assert abs(report[name] - report["truth"][name]) / report["truth"][name] < 1e-3, name
    for name in ("u0", "v0"):
        assert abs(report[name] - report["truth"][name]) < 0.5, name
    assert all(report["std_statistical"][name] > 0 for name in ("fu", "fv", "skew", "u0", "v0"))
    assert report["frames_used"] == 24 and report["frames_rejected"] == 0 and report["method"] == "refined"
    assert len(report["K"]) == 3 and report["rms_reprojection_px"] < 0.1
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 24 and (out / "calibration.json").exists()
    assert report["report"] == str(out / "report.html") and (out / "report.html").stat().st_size > 10_000  # said where
    assert json.loads((out / "session.json").read_text())["status"] == "complete"


def test_bad_demo_input_gets_one_line_and_a_nonzero_exit():
    result = run_rig("demo", "--groups", "3")
    assert result.returncode == 1
    assert result.stderr.strip() == "error: 3 groups requested; at least 5 are needed (8 or more give steady results)"
    assert "Traceback" not in result.stderr + result.stdout


def test_split_halves_and_compare_say_in_words_whether_calibrations_agree(demo, tmp_path):
    out, _ = demo
    result = runner.invoke(app, ["calibrate", str(out), "--split", "--json", "--out", str(tmp_path / "camera.yaml")])
    assert result.exit_code == 0, result.output
    split = json.loads(result.stdout)["split"]
    assert split["a"]["groups"] == [1, 3, 5, 7] and split["b"]["groups"] == [2, 4, 6, 8]
    assert split["verdict"].startswith("the two halves (4 and 4 groups): projections differ by")
    assert split["verdict"].endswith("consistent") and split["max_difference_px"] < 0.5
    result = runner.invoke(app, ["compare", str(out), str(out / "calibration.json"), "--json"])
    same = json.loads(result.stdout)
    assert result.exit_code == 0 and same["consistent"] and same["max_difference_px"] < 1e-6
    # The export is the zero-skew refit (skew 0.2 px held at 0): compare says so, and what it costs.
    result = runner.invoke(app, ["compare", str(out), str(tmp_path / "camera.yaml"), "--out", str(tmp_path / "map.png")])
    assert result.exit_code == 0, result.output
    assert "OpenCV YAML, no covariance" in result.stdout and "not consistent" not in result.stdout
    assert "B is A's zero-skew refit (the model every export carries), not another calibration" in " ".join(result.stdout.split())
    result = runner.invoke(app, ["compare", str(tmp_path / "camera.yaml"), str(out), "--json"])
    refit = json.loads(result.stdout)
    assert refit["zero_skew_refit"] == "a" and refit["consistent"] and 0 < refit["max_difference_px"] < 1.0
    # A camera that is not the refit (its u0 moved by 0.3 px) is judged as another calibration.
    import cv2

    storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    K, distortion = storage.getNode("camera_matrix").mat(), storage.getNode("distortion_coefficients").mat()
    storage.release()
    K[0, 2] += 0.3
    moved = cv2.FileStorage(str(tmp_path / "moved.yaml"), cv2.FILE_STORAGE_WRITE)
    for name, value in (("image_width", 1024), ("image_height", 1024), ("camera_matrix", K), ("distortion_coefficients", distortion)):
        moved.write(name, value)
    moved.release()
    result = runner.invoke(app, ["compare", str(out), str(tmp_path / "moved.yaml"), "--json"])
    assert json.loads(result.stdout)["zero_skew_refit"] is None and not json.loads(result.stdout)["consistent"]
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    result = runner.invoke(app, ["compare", str(out), str(tmp_path / "missing.json")])
    assert result.exit_code == 1 and "does not exist" in result.output


def test_the_stage_geometry_feeds_the_true_displacements_and_the_budget(demo, tmp_path):
    out, report = demo
    budget = report["budget"]
    assert budget["stage_geometry"]["squareness_sigma_deg"] == [0.05, 0.05, 0.05]  # the stated default, never silence
    for name in ("fu", "fv", "skew", "u0", "v0"):
        assert budget["total"][name] ** 2 == pytest.approx(budget["statistical"][name] ** 2 + budget["systematic"][name] ** 2)
        assert budget["terms"]["stage geometry"][name] > 10 * budget["statistical"][name]
    measured = tmp_path / "rig.toml"
    measured.write_text(
        "[stage.geometry]\nsquareness_deg = [0.1, 0.0, 0.0]\nsquareness_sigma_deg = [0.0, 0.0, 0.0]\n"
        "scale_sigma_percent = [0.0, 0.0, 0.0]\nrepeatability_mm = 0.0\nrotation_sigma_deg = 0.0\n"
    )
    result = runner.invoke(app, ["calibrate", str(out), "--config", str(measured), "--json"])
    assert result.exit_code == 0, result.output
    told = json.loads(result.stdout)
    assert told["budget"]["stage_geometry"]["squareness_deg"] == [0.1, 0.0, 0.0]
    assert told["budget"]["total"] == pytest.approx(told["budget"]["statistical"])  # nothing left unknown
    # The fake stage is square: telling the calibration it is not moves the estimate by far more than its noise.
    assert max(abs(told[n] - report[n]) / report["std_statistical"][n] for n in ("fu", "skew", "v0")) > 20
    both = tmp_path / "both.toml"
    both.write_text("[stage.geometry]\nsquareness_deg = [0.1, 0.0, 0.0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    result = runner.invoke(app, ["config", "check", str(both)])
    assert result.exit_code == 1 and "stage.fake-grbl.geometry" in result.output and "not both" in result.output


def test_both_kinds_of_one_sigma_are_named_wherever_they_are_shown(demo):
    out, report = demo
    budget = report["budget"]
    assert report["std_statistical"] == budget["statistical"] and report["std_total"] == budget["total"]
    assert all(report["std_total"][n] >= report["std_statistical"][n] for n in report["std_statistical"])
    result = runner.invoke(app, ["calibrate", str(out)])
    assert result.exit_code == 0, result.output
    assert "1-sigma total" in result.stdout and "1-sigma statistical" in result.stdout
    page = (out / "report.html").read_text()
    assert "<th>1-sigma total</th><th>1-sigma statistical</th>" in page.replace("\n", "") and "fu known to +/-" in page


def test_a_version_1_calibration_reads_with_both_kinds_of_one_sigma(demo, tmp_path):
    from rig.records import SelfcalResult

    out, report = demo
    old = json.loads((out / "calibration.json").read_text())
    old["std"] = old.pop("std_statistical")
    del old["std_total"]
    old["schema_version"] = 1
    (tmp_path / "old.json").write_text(json.dumps(old))
    loaded = SelfcalResult.load(tmp_path / "old.json")
    assert loaded.schema_version == 2 and loaded.std_statistical == report["std_statistical"] and loaded.std_total == report["std_total"]
