"""``rig validate`` as a user runs it: a camera calibrated on a wall, then a session of a
room's corner (two textured walls at 90 degrees) rebuilt with that calibration; the angle
and the walls' distances against the world file's truth, --known values, and the mistakes
a user can make, each one line."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from fakes.world import NoiseTexture, Plane, World, WorldCamera, default_world
from rig.cli import app
from rig.storage import write_model_atomic
from tests.rig.small_sessions import calibrated_session

runner = CliRunner()
CAMERA = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)


def corner_world(camera: WorldCamera, mount) -> World:
    """The shipped example's corner (examples/worlds/corner.json) before the given camera."""
    half = 750.0 / np.sqrt(2.0)
    walls = [
        Plane(
            name="left wall",
            center_mm=(-half, 0.0, 1000.0 - half),
            rotation_deg=(0.0, -45.0, 0.0),
            size_mm=(1500.0, 3000.0),
            texture=NoiseTexture(seed=11),
        ),
        Plane(
            name="right wall",
            center_mm=(half, 0.0, 1000.0 - half),
            rotation_deg=(0.0, 45.0, 0.0),
            size_mm=(1500.0, 3000.0),
            texture=NoiseTexture(seed=12),
        ),
    ]
    return World(camera=camera, mount=mount, planes=walls)


@pytest.fixture(scope="module")
def wall_and_corner(tmp_path_factory):
    """(calibrated wall session, complete corner session) of one small camera on one mount."""
    root = tmp_path_factory.mktemp("validate")
    wall = default_world(5)
    wall.camera = CAMERA
    _, _, calibrated = calibrated_session(root, wall)
    corner = corner_world(CAMERA, wall.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)}))
    write_model_atomic(root / "corner.json", corner)
    (root / "corner.toml").write_text(f'[fake]\nworld = "{root / "corner.json"}"\n')
    session = root / "corner"
    acquired = runner.invoke(
        app, ["acquire", str(root / "plan.json"), "--out", str(session), "--config", str(root / "corner.toml"), "--dry-run"]
    )
    assert acquired.exit_code == 0, acquired.output
    return calibrated, session


def test_the_corner_is_rebuilt_at_ninety_degrees_within_its_sigma(wall_and_corner):
    calibrated, corner = wall_and_corner
    result = runner.invoke(app, ["validate", str(corner), "--calibration", str(calibrated), "--known", "distance2=707.107"])
    assert result.exit_code == 0, result.output
    said = " ".join(result.stdout.split())
    assert "every check within 3 sigma" in said
    record = json.loads((corner / "validation.json").read_text())
    assert record["calibration"] == str(calibrated / "calibration.json")
    assert len(record["planes"]) == 2 and all(p["groups"] >= 5 for p in record["planes"])
    checks = {(c["name"], c["source"]): c for c in record["checks"]}
    angle = checks["angle12", "world"]
    assert angle["expected"] == pytest.approx(90.0, abs=1e-9)
    assert angle["sigmas"] <= 2.0 and angle["std_total"] < 0.2
    for name in ("distance1", "distance2"):
        assert checks[name, "world"]["sigmas"] <= 2.0
    # The walls are 707 mm and 495 mm from the camera at stage zero (the mount is offset
    # 150 mm on each axis); --known numbers planes as printed, largest first.
    assert sorted(round(p["distance_mm"]["value"]) for p in record["planes"]) == [495, 707]
    assert checks["distance2", "known"]["consistent"] is (round(record["planes"][1]["distance_mm"]["value"]) == 707)
    for plane in record["planes"]:
        d = plane["distance_mm"]
        assert d["std_total"] == pytest.approx(np.hypot(d["std_statistical"], d["std_calibration"]))


def test_a_known_angle_the_scene_does_not_have_fails_the_check(wall_and_corner):
    calibrated, corner = wall_and_corner
    result = runner.invoke(app, ["validate", str(corner), "--calibration", str(calibrated), "--known", "angle=85", "--json"])
    assert result.exit_code == 1
    record = json.loads(result.stdout)
    known = [c for c in record["checks"] if c["source"] == "known"]
    assert [(c["name"], c["consistent"]) for c in known] == [("angle12", False)] and known[0]["sigmas"] > 10


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["--known", "angel=90"], "is not NAME=VALUE"),
        (["--known", "angle11=90"], "between two different planes"),
        (["--known", "distance0=90"], "numbered from 1"),
    ],
)
def test_a_mistyped_known_value_is_one_line_before_any_work(tmp_path, arguments, expected):
    result = runner.invoke(app, ["validate", str(tmp_path / "missing"), *arguments])
    assert (result.exit_code == 1 and result.exception is None) or isinstance(result.exception, SystemExit)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0]


def test_a_session_without_a_calibration_says_where_to_get_one(wall_and_corner):
    _, corner = wall_and_corner
    result = runner.invoke(app, ["validate", str(corner)])
    assert result.exit_code == 1
    line = result.stderr.strip().splitlines()[-1]
    assert "has no calibration.json" in line and "--calibration" in line
    assert not (corner / "validation.json").exists() or json.loads((corner / "validation.json").read_text())["checks"]
