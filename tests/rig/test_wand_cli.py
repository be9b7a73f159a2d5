import json

import cv2
import numpy as np
from typer.testing import CliRunner

from rig.cli import app

runner = CliRunner()


def test_wand_acquire_dry_run_then_calibrate_with_json_and_opencv_yaml(tmp_path):
    out = tmp_path / "wand"
    result = runner.invoke(app, ["wand", "acquire", "--out", str(out), "--frames", "150", "--seed", "4", "--dry-run"])
    assert result.exit_code == 0, result.output
    assert len((out / "frames.jsonl").read_text().splitlines()) == 150
    result = runner.invoke(app, ["wand", "calibrate", str(out), "--json", "--out", str(tmp_path / "stereo.yaml")])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert "bundle adjustment" in result.stderr
    assert abs(report["K_left"][0][0] - 1200.0) / 1200.0 < 5e-3
    assert report["wand_score"] < 0.2 and report["frames"] == 150 and report["std"]["left.fu"] > 0
    storage = cv2.FileStorage(str(tmp_path / "stereo.yaml"), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(storage.getNode("K1").mat(), report["K_left"])
    np.testing.assert_allclose(storage.getNode("T").mat().ravel(), report["T_mm"])
    assert storage.getNode("D2").mat().shape == (1, 5)
    assert json.loads((out / "wand_calibration.json").read_text())["R"] == report["R"]


def test_wand_commands_refuse_what_they_cannot_do(tmp_path):
    result = runner.invoke(app, ["wand", "acquire", "--out", str(tmp_path / "w")])
    assert result.exit_code == 1 and "no camera pair configured" in result.output
    result = runner.invoke(app, ["wand", "calibrate", str(tmp_path), "--method", "magic"])
    assert result.exit_code == 1 and "--method must be one of 'es', 'ba', got 'magic'" in result.output


def test_wand_acquire_from_two_configured_cameras(tmp_path):
    from fakes.wand import WandImaging, paper_rig, render_wand, wand_trajectory

    frames = render_wand(paper_rig(), wand_trajectory(120, seed=7, spread_mm=(350.0, 200.0, 400.0)), WandImaging(seed=7))
    for side, images in (("left", frames.left), ("right", frames.right)):
        (tmp_path / side).mkdir()
        for index, image in enumerate(images):
            cv2.imwrite(str(tmp_path / side / f"img_{index:04d}.png"), image)
    config = tmp_path / "rig.toml"
    config.write_text(
        f'[wand]\nbar_length_mm = 750.6\n[wand.left]\ndriver = "opencv"\nsource = "{tmp_path}/left/img_%04d.png"\n'
        f'[wand.right]\ndriver = "opencv"\nsource = "{tmp_path}/right/img_%04d.png"\n'
    )
    out = tmp_path / "pair"
    result = runner.invoke(app, ["wand", "acquire", "--out", str(out), "--frames", "120", "--config", str(config)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["wand", "calibrate", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert abs(json.loads(result.stdout)["K_right"][0][0] - 1200.0) / 1200.0 < 5e-3
    short = tmp_path / "short"
    result = runner.invoke(app, ["wand", "acquire", "--out", str(short), "--frames", "130", "--config", str(config)])
    assert result.exit_code == 1 and "no frame" in result.output
    assert json.loads((short / "session.json").read_text())["status"] == "failed"
    assert len((short / "frames.jsonl").read_text().splitlines()) == 120
