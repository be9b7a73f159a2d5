import json

import pytest
from pydantic import ValidationError

from fakes.world import CheckerboardTexture, Plane, World, WorldFileError, default_world
from rig.storage import write_model_atomic


def test_a_world_survives_a_round_trip_through_its_file(tmp_path):
    world = default_world(seed=4)
    world.planes.append(Plane(name="board", center_mm=(0, 0, 700), texture=CheckerboardTexture(columns=9, rows=6)))
    world.stage_position_mm = (10.0, -5.0, 2.5)
    path = tmp_path / "world.json"
    write_model_atomic(path, world)
    loaded = World.load(path)
    assert loaded == world
    assert json.loads(path.read_text())["schema_version"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["world.json"]


def test_a_broken_world_file_names_the_file_and_its_first_bad_field(tmp_path):
    data = default_world().model_dump(mode="json")
    data["camera"]["fu"] = -3
    path = tmp_path / "world.json"
    path.write_text(json.dumps(data))
    with pytest.raises(WorldFileError, match=r"world.json is not a valid world file \(camera.fu: Input should be greater than 0\)"):
        World.load(path)
    data["camera"]["fu"] = 1000.0
    data["planes"][0]["texture"]["kind"] = "marble"
    path.write_text(json.dumps(data))
    with pytest.raises(WorldFileError, match=r"\(planes.0.texture: Input tag 'marble'"):
        World.load(path)


def test_plane_names_must_be_unique():
    world = default_world()
    with pytest.raises(ValidationError, match="plane names must be unique"):
        World(camera=world.camera, planes=[world.planes[0], world.planes[0]])


def test_the_camera_pose_follows_the_stage():
    world = default_world()
    world.mount = world.mount.model_copy(update={"offset_mm": (5.0, 0.0, -20.0)})
    rotation, centre = world.camera_pose((100.0, 50.0, 0.0))
    assert centre.tolist() == [105.0, 50.0, -20.0]
    assert abs(abs(float((rotation @ rotation.T).trace())) - 3.0) < 1e-12
