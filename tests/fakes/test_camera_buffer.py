"""A camera with a frame buffer hands back views from before the move; flushing drains it."""

import threading

import numpy as np

from fakes.camera import FakeCamera
from fakes.render import Renderer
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


def test_a_frame_read_after_the_next_move_shows_where_the_stage_was_at_its_grab():
    world = default_world(2)
    world.camera = world.camera.model_copy(update={"width_px": 96, "height_px": 96, "u0": 47.5, "v0": 47.5, "fu": 100.0, "fv": 100.0})
    world.photometry = world.photometry.model_copy(update={"read_noise": 0.0, "shot_noise": False})
    camera = FakeCamera(world)
    gate = threading.Event()
    camera._render_thread.submit(gate.wait, 10.0)  # holds the render until the stage has moved on
    world.move_stage(np.array([-50.0, 0.0, 0.0]))
    grabbed = camera.grab()
    world.move_stage(np.array([50.0, 0.0, 0.0]))
    later = camera.grab()
    gate.set()
    at_grab = world.model_copy(update={"stage_position_mm": (-50.0, 0.0, 0.0)})
    np.testing.assert_array_equal(grabbed.image, Renderer(at_grab).render(at_grab, noise=False))
    assert not np.array_equal(grabbed.image, later.image)
    camera.close()
