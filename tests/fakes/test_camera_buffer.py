"""A camera with a frame buffer hands back views from before the move; flushing drains it."""

import numpy as np

from fakes.camera import FakeCamera
from fakes.world import default_world
from rig.config import RigConfig
from rig.devices.cameras import FakeCameraConfig
from rig.hardware import open_rig


def visit(camera: FakeCamera, positions) -> list[tuple[float, ...]]:
    seen = []
    for position in positions:
        camera.world.move_stage(np.asarray(position, float))
        seen.append(tuple(camera.grab().metadata["stage_position_mm"]))
    return seen


def test_a_buffered_camera_is_stale_until_its_buffer_is_flushed():
    positions = [(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (10.0, 20.0, 0.0), (10.0, 20.0, 30.0)]
    stale = visit(FakeCamera(default_world(1), buffered_frames=2), positions)
    assert stale == [positions[0], positions[0], positions[0], positions[1]]  # two grabs behind
    fresh = visit(FakeCamera(default_world(1), buffered_frames=2, flush_frames=2), positions)
    assert fresh == positions


def test_a_dry_run_uses_the_configured_fake_camera_with_its_buffer():
    config = RigConfig(camera=FakeCameraConfig(buffered_frames=1, flush_frames=1))
    with open_rig(config, dry_run=True) as rig:
        rig.stage.home()
        target = [-100.0, -120.0, -140.0]
        rig.stage.move_to(target)
        assert rig.camera.grab().metadata["stage_position_mm"] == tuple(target)
