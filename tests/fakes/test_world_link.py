import numpy as np

from drivers.stage.cia402 import Cia402Axis, Cia402Stage
from drivers.stage.grbl import GrblStage
from drivers.stage.zaber import ZaberAxis, ZaberStage
from fakes.camera import FakeCamera
from fakes.cia402_sim import Cia402Simulator
from fakes.grbl_sim import GrblSimulator
from fakes.world import default_world
from fakes.world_link import WorldLink
from fakes.zaber_sim import ZaberSimulator


def test_each_simulator_moves_the_world_the_fake_camera_renders():
    world = default_world(seed=1)
    camera = FakeCamera(world)
    with (
        GrblSimulator(max_rate_mm_min=(60000.0,) * 3, acceleration_mm_s2=(20000.0,) * 3, listener=WorldLink(world)) as sim,
        GrblStage(sim.port, settle_s=0.0) as stage,
    ):
        stage.home()
        stage.move_to([-12.5, -3.0, -40.0])
    assert world.stage_position_mm == (-12.5, -3.0, -40.0)
    assert camera.grab().metadata["stage_position_mm"] == (-12.5, -3.0, -40.0)

    with ZaberSimulator(listener=WorldLink(world, (0.0001,) * 3)) as sim:
        axes = [ZaberAxis(n, d, 1, 0.0001, 0.0, 190.0, 40.0, 400.0) for n, d in (("x", 1), ("y", 2), ("z", 3))]
        with ZaberStage(sim.port, axes, settle_s=0.0) as stage:
            stage.home()
            stage.move_to([5.0, 6.0, 7.0])
    np.testing.assert_allclose(world.stage_position_mm, (5.0, 6.0, 7.0))

    with Cia402Simulator("world-link", listener=WorldLink(world, (0.001,) * 3)) as sim:
        axes = [Cia402Axis(n, i, 1000.0, -100.0, 100.0, 200.0, 4000.0) for n, i in (("x", 1), ("y", 2), ("z", 3))]
        with Cia402Stage({"interface": "virtual", "channel": "world-link"}, axes, settle_s=0.0) as stage:
            stage.home()
            read_back = stage.move_to([-1.0, 2.0, -3.0])
    np.testing.assert_allclose(read_back, (-1.0, 2.0, -3.0))
    np.testing.assert_allclose(world.stage_position_mm, (-1.0, 2.0, -3.0), atol=1e-9)
