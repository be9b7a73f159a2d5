import json
import re

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from rig.cli import app
from rig.export import ExportError, export_pair
from rig.records import WandResult
from tests.rig.browser import open_in_browser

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
    first, second = report["cameras"]
    assert abs(first["K"][0][0] - 1200.0) / 1200.0 < 5e-3 and first["R"] == np.eye(3).tolist() and first["T_mm"] == [0.0] * 3
    assert report["wand_score"] < 0.2 and report["frames"] == 150 and report["std"]["left.fu"] > 0
    assert report["schema_version"] == 2 and first["image_size"] == second["image_size"] == [512, 512]
    storage = cv2.FileStorage(str(tmp_path / "stereo.yaml"), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(storage.getNode("K1").mat(), first["K"])
    np.testing.assert_allclose(storage.getNode("T").mat().ravel(), second["T_mm"])
    assert storage.getNode("D2").mat().shape == (1, 5)
    assert json.loads((out / "wand_calibration.json").read_text())["cameras"] == report["cameras"]
    figures, loaded, verdict = open_in_browser(out / "report.html")
    assert figures == loaded == 3 and sorted(p.name for p in (out / "report").iterdir()) == [
        "bar_length.png",
        "camera_pair_and_wand_volume.png",
        "reprojection_per_camera.png",
    ]
    match = re.match(r"RMS (0\.\d+) px \(left 0\.\d+, right 0\.\d+\) over (\d+) of 150 frame pairs; wand score (0\.\d+)%", verdict)
    assert match is not None, verdict
    assert float(match.group(1)) == pytest.approx(report["rms_reprojection_px"], abs=1e-3)
    assert int(match.group(2)) == report["frames_used"] and float(match.group(3)) == pytest.approx(report["wand_score"], abs=1e-3)
    (out / "report.html").unlink()
    result = runner.invoke(app, ["report", str(out)])  # rebuilt from what the calibration stored
    assert result.exit_code == 0 and (out / "report.html").exists(), result.output
    check_pair_exports(WandResult.load(out / "wand_calibration.json"), tmp_path)
    # The pair the session holds, exported again without recalibrating: the same file.
    result = runner.invoke(app, ["export", str(out), "--format", "opencv", "--out", str(tmp_path / "again.yaml")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "again.yaml").read_bytes() == (tmp_path / "stereo.yaml").read_bytes()
    result = runner.invoke(app, ["export", str(out), "--format", "colmap", "--out", str(tmp_path / "cameras.txt")])
    assert result.exit_code == 1 and "a camera pair exports as opencv, ros, kalibr, json, not colmap" in result.output, result.output
    # As a user reads it: the rotation, the RMS and the score with its unit; and the paper's ES says what it assumes.
    said = " ".join(runner.invoke(app, ["wand", "calibrate", str(out)]).stdout.split())
    assert re.search(r"right from left: T \[[^]]+\] mm, rotated \d+\.\d{3} deg", said), said
    assert re.search(r"RMS 0\.\d{3} px; wand score 0\.\d{4} % \(the reconstructed bar's length: 100 x its std / mean\)", said), said
    said = " ".join(runner.invoke(app, ["wand", "calibrate", str(out), "--method", "es"]).stdout.split())
    assert "one focal length shared by the cameras (fu = fv = f in each" in said, said
    es, ba = said.split("the bundle adjustment of the same frames gives (--method ba; not saved):")
    assert "RMS" not in es and "+-" not in es  # the strategy gives no 1-sigma
    assert re.search(r"left: fu \d+\.\d{3} \+- \d\.\d{3}", ba) and "RMS 0." in ba, ba  # what BA gives, with its 1-sigma
    assert json.loads((out / "wand_calibration.json").read_text())["method"] == "es"  # the one asked for is saved
    # compare holds one camera against another: a wand session is named as what it is, not sent to 'rig calibrate'.
    result = runner.invoke(app, ["compare", str(out), str(tmp_path / "again.yaml")])
    assert result.exit_code == 1 and f"{out} is a wand session, a calibration of several cameras together" in result.output
    assert "rig calibrate" not in result.output


def check_pair_exports(record, tmp_path):
    """ROS camera_info pair (rectified rows agree) and Kalibr camchain (the pose in metres), read with PyYAML."""
    first, second = record.cameras
    K1, K2, R, T = (np.asarray(m, float) for m in (first.K, second.K, second.R, second.T_mm))
    D1, D2 = (np.array([*d, 0.0, 0.0, 0.0]) for d in (first.distortion, second.distortion))
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-500, 900, 50), rng.uniform(-300, 300, 50), rng.uniform(3000, 4200, 50)])
    left_px = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K1, D1)[0]
    right_px = cv2.projectPoints(points @ R.T + T, np.zeros(3), np.zeros(3), K2, D2)[0]
    files = export_pair(record, "ros", tmp_path / "pair.yaml")
    assert [f.name for f in files] == ["pair_left.yaml", "pair_right.yaml"]
    rectified = []
    for file, pixels in zip(files, (left_px, right_px), strict=True):
        info = yaml.safe_load(file.read_text())
        K = np.reshape(info["camera_matrix"]["data"], (3, 3))
        D = np.asarray(info["distortion_coefficients"]["data"])
        R_rect = np.reshape(info["rectification_matrix"]["data"], (3, 3))
        P = np.reshape(info["projection_matrix"]["data"], (3, 4))
        rectified.append(cv2.undistortPoints(pixels, K, D, R=R_rect, P=P).reshape(-1, 2))
        np.testing.assert_allclose(R_rect @ R_rect.T, np.eye(3), atol=1e-9)
    assert P[0, 3] == pytest.approx(-P[0, 0] * np.linalg.norm(T), rel=1e-6)  # ROS: Tx = -fx' * baseline
    np.testing.assert_allclose(rectified[0][:, 1], rectified[1][:, 1], atol=1e-4)  # rectified: same row in both
    (file,) = export_pair(record, "kalibr", tmp_path / "camchain.yaml")
    chain = yaml.safe_load(file.read_text())
    transform = np.asarray(chain["cam1"]["T_cn_cnm1"])
    np.testing.assert_allclose(transform[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(transform[:3, 3] * 1000.0, T, atol=1e-9)
    fu, fv, pu, pv = chain["cam1"]["intrinsics"]
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
    read_back = cv2.projectPoints(points @ R.T + T, np.zeros(3), np.zeros(3), K, np.asarray(chain["cam1"]["distortion_coeffs"]))[0]
    np.testing.assert_allclose(read_back, right_px, atol=1e-6)
    with pytest.raises(ExportError, match="a camera pair exports as opencv, ros, kalibr, json, not colmap"):
        export_pair(record, "colmap", tmp_path / "cameras.txt")
    check_pairs_read_back(record, tmp_path)


def check_pairs_read_back(record, tmp_path):
    """Every pair format reads back as the pair it wrote (ROS's pose from its rectification)."""
    from rig.export import read_pair
    from rig.export.pair import pair_model

    written = pair_model(record)
    for fmt, name in (("opencv", "stereo.yaml"), ("ros", "pair.yaml"), ("kalibr", "camchain.yaml"), ("json", "pair.json")):
        export_pair(record, fmt, tmp_path / f"back-{name}")
        read = read_pair(tmp_path / f"back-{name}", fmt)
        for got, wanted in zip(read.cameras, written.cameras, strict=True):
            assert got.image_size == wanted.image_size, fmt
            np.testing.assert_allclose(got.K, wanted.K, rtol=1e-15, err_msg=fmt)
            np.testing.assert_allclose(got.lens_coefficients, wanted.lens_coefficients, rtol=1e-15, atol=1e-18, err_msg=fmt)
        exact = fmt != "ros"  # ROS holds the pose as rectifying rotations and a baseline, computed
        np.testing.assert_allclose(read.R, written.R, atol=1e-15 if exact else 1e-9, err_msg=fmt)
        np.testing.assert_allclose(read.T_mm, written.T_mm, atol=1e-12 if exact else 1e-6, err_msg=fmt)


def test_wand_commands_refuse_what_they_cannot_do(tmp_path):
    result = runner.invoke(app, ["wand", "acquire", "--out", str(tmp_path / "w")])
    assert result.exit_code == 1 and "no wand cameras configured" in result.output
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
    assert abs(json.loads(result.stdout)["cameras"][1]["K"][0][0] - 1200.0) / 1200.0 < 5e-3
    short = tmp_path / "short"
    result = runner.invoke(app, ["wand", "acquire", "--out", str(short), "--frames", "130", "--config", str(config)])
    assert result.exit_code == 1 and "no frame" in result.output
    assert json.loads((short / "session.json").read_text())["status"] == "failed"
    assert len((short / "frames.jsonl").read_text().splitlines()) == 120


def test_a_wand_session_that_lies_is_refused_before_calibrating(tmp_path):
    out = tmp_path / "wand"
    assert runner.invoke(app, ["wand", "acquire", "--out", str(out), "--frames", "20", "--seed", "1", "--dry-run"]).exit_code == 0
    record = json.loads((out / "session.json").read_text())
    for bad in (-750.6, 0, "long"):
        (out / "session.json").write_text(json.dumps({**record, "bar_length_mm": bad}))
        result = runner.invoke(app, ["wand", "calibrate", str(out)])
        assert result.exit_code == 1 and "bar_length_mm" in result.output and "Traceback" not in result.output, result.output
    (out / "session.json").write_text(json.dumps(record))
    lines = (out / "frames.jsonl").read_text().splitlines()
    (out / "frames.jsonl").write_text("\n".join([lines[0], *lines]) + "\n")
    result = runner.invoke(app, ["wand", "calibrate", str(out)])
    assert result.exit_code == 1 and "once each in order (duplicated: [0], missing: none); the session is damaged" in result.output, (
        result.output
    )


def test_an_interrupted_wand_session_resumes_to_the_pairs_an_uninterrupted_one_records(tmp_path):
    import os
    import signal

    from rig.acquisition.wand import acquire_wand
    from rig.config import RigConfig
    from rig.records import SessionDirectory

    whole = tmp_path / "whole"
    assert runner.invoke(app, ["wand", "acquire", "--out", str(whole), "--frames", "24", "--seed", "3", "--dry-run"]).exit_code == 0

    def ctrl_c_after_ten(done, total):
        if done == 10:
            os.kill(os.getpid(), signal.SIGINT)

    cut = tmp_path / "cut"
    _, status = acquire_wand(cut, RigConfig(), 24, dry_run=True, seed=3, on_frame=ctrl_c_after_ten)
    assert (
        status == "interrupted"
        and SessionDirectory(cut).read().reason == f"SIGINT received; resume with 'rig wand acquire --resume --out {cut}'"
    )
    # The next pair half-written when it stopped (its left image, no record) is taken again.
    (cut / "images" / "cam0_00010.png").write_bytes((cut / "images" / "cam0_00009.png").read_bytes())
    result = runner.invoke(app, ["wand", "acquire", "--out", str(cut), "--resume"])  # its own frames, seed and dry run
    assert result.exit_code == 0 and "wand session complete: 24 frame pairs" in result.output, result.output
    pairs = lambda out: [(r.index, *(view.sha256 for view in r.views)) for r in SessionDirectory(out).wand_frames()]  # noqa: E731
    assert pairs(cut) == pairs(whole)
    result = runner.invoke(app, ["wand", "acquire", "--out", str(cut), "--resume"])
    assert result.exit_code == 1 and "is complete; only an interrupted or failed session can be resumed" in result.output
