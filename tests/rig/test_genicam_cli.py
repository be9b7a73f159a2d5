"""GenICam cameras as a user meets them: `rig camera list` finds a GigE Vision camera on the
network, and a dry run with `driver = "genicam"` goes through the full GigE Vision path (the
real driver on the simulated camera, which shows the simulated world) to a calibration."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rig.records import SessionDirectory

# Every test here drives Aravis's fake GigE Vision camera.
pytestmark = pytest.mark.genicam


def run_rig(*arguments: str, cwd, timeout: float = 300) -> subprocess.CompletedProcess:
    environment = {**os.environ, "XDG_STATE_HOME": str(cwd / "state"), "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "200"}
    command = [sys.executable, "-c", "from rig.cli import app; app()", *arguments]
    return subprocess.run(command, cwd=cwd, env=environment, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def genicam_config(tmp_path, small_rig_config):
    config = tmp_path / "rig-genicam.toml"
    config.write_text(small_rig_config.read_text() + '\n[camera]\ndriver = "genicam"\nserial = "CAM7"\nexposure_us = 10000\n')
    return config


def test_camera_list_shows_a_gige_camera_on_the_network(tmp_path, small_rig_config):
    from fakes.genicam_sim import GenicamSimulator
    from fakes.world import World

    world = World.load(small_rig_config.parent / "world.json")
    with GenicamSimulator(world, serial="LIST1"):
        result = run_rig("camera", "list", cwd=tmp_path)
        features = run_rig("camera", "list", "--features", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if "LIST1" in line)
    assert row.split() == ["Aravis", "Fake", "LIST1", "127.0.0.1", "GigEVision"]
    # The feature tree, as the camera's GenICam XML describes it, with the values it holds now.
    assert features.returncode == 0, features.stderr
    tree = features.stdout.splitlines()
    assert "genicam camera (vendor Aravis, model Fake, serial LIST1, address 127.0.0.1, protocol GigEVision): features" in tree
    assert "Root/" in tree and "  ImageFormatControl/" in tree
    assert f"    Width = {world.camera.width_px}  [IntegerNode]" in tree and "    PixelFormat = Mono8  [Enumeration]" in tree
    assert "    TriggerSoftware = (command)  [Command]" in tree


def test_a_dry_run_calibrates_through_the_gige_vision_path(tmp_path, genicam_config):
    assert run_rig("plan", "selfcal", "--out", "plan.json", "--config", str(genicam_config), cwd=tmp_path).returncode == 0
    acquired = run_rig("acquire", "plan.json", "--out", "s1", "--config", str(genicam_config), "--dry-run", cwd=tmp_path)
    assert acquired.returncode == 0, acquired.stderr
    records = SessionDirectory(tmp_path / "s1").frames()
    assert {r.camera_id for r in records} == {"genicam-CAM7"}  # the GigE Vision driver took every frame
    device = [r.device for r in records]
    assert all(d is not None and d.exposure_us == 10000.0 and d.trigger == "software" for d in device)
    assert [d.frame_id for d in device] == sorted({d.frame_id for d in device})  # one exposure a frame, in order
    calibrated = run_rig("calibrate", "s1", "--json", cwd=tmp_path)
    assert calibrated.returncode == 0, calibrated.stderr
    result = json.loads(calibrated.stdout)
    relative = np.array([result["fu"] - 640.0, result["fv"] - 640.0]) / 640.0
    assert np.all(np.abs(relative) < 1e-3), result  # the fake camera's own tolerance


def test_a_setting_the_camera_does_not_offer_fails_the_dry_run_in_one_line(tmp_path, genicam_config):
    genicam_config.write_text(genicam_config.read_text().replace("exposure_us = 10000", 'exposure_us = 10000\npixel_format = "Mono12"'))
    result = run_rig("camera", "snap", "--out", "f.png", "--dry-run", "--config", str(genicam_config), cwd=tmp_path)
    assert result.returncode == 1 and not (tmp_path / "f.png").exists()
    assert result.stderr.strip().splitlines() == [
        "error: camera genicam-CAM7: PixelFormat Mono12 is not offered; it offers BayerBG8, BayerGB8, BayerGR8, BayerRG8, Mono8, RGB8, Mono16"
    ]


def test_rig_demo_with_the_genicam_camera_calibrates_within_the_fake_camera_s_tolerance(tmp_path):
    result = run_rig("demo", "--camera", "genicam", "--groups", "5", "--json", "--out", "demo", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert all(abs(report[name] - report["truth"][name]) / report["truth"][name] < 1e-3 for name in ("fu", "fv")), report
    assert {r.camera_id for r in SessionDirectory(tmp_path / "demo").frames()} == {"genicam-DEMO0001"}
