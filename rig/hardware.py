"""Builds the stage and camera a config names: real drivers, or their simulators.

``dry_run`` (and the built-in fake rig) swaps the configured hardware for the simulator of
the same device, so the same driver code, plan and session code run against it, and the
simulated stage carries the fake camera through ``fakes.World``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from drivers.camera import Camera
from drivers.stage import Stage
from rig.config import RigConfig


@dataclass
class Rig:
    stage: Stage
    camera: Camera
    world: object | None  # fakes.World when simulated
    simulated: bool
    simulator: object | None = None  # the stage simulator, for fault injection in tests


def simulated_world(config: RigConfig):
    """The fakes.World behind the fake drivers: the config's world file, or the default
    world centred on the middle of the stage's travel."""
    from fakes.world import Mount, World, default_world

    world = World.load(config.fake.world) if config.fake.world else default_world(config.fake.seed)
    if not config.fake.world:
        # Centre the scene on the middle of the stage's travel.
        centre = [(a.minimum_mm + a.maximum_mm) / 2.0 for a in config.stage.axes] + [0.0] * (3 - len(config.stage.axes))
        world.mount = Mount(rotation_deg=world.mount.rotation_deg, offset_mm=tuple(-c for c in centre))
    return world


@contextlib.contextmanager
def open_rig(config: RigConfig, dry_run: bool = False) -> Iterator[Rig]:
    """The stage and camera of ``config`` (simulated when its drivers are fakes or
    ``dry_run``), closed on exit."""
    simulated = dry_run or config.stage.driver == "fake-grbl"
    with contextlib.ExitStack() as stack:
        world = simulated_world(config) if simulated or config.camera.driver == "fake" else None
        simulator = None
        if simulated:
            stage, simulator = stack.enter_context(_open_stage(config, world, stack))
        else:
            stage = stack.enter_context(_open_real_stage(config))
        if simulated or config.camera.driver == "fake":
            from fakes.camera import FakeCamera

            camera = stack.enter_context(FakeCamera(world))
        else:
            from drivers.opencv_camera import OpenCVCamera

            cam = config.camera
            camera = stack.enter_context(OpenCVCamera(cam.source, cam.width_px, cam.height_px, cam.exposure))
        yield Rig(stage=stage, camera=camera, world=world, simulated=simulated, simulator=simulator)


def _grbl(config: RigConfig, port: str):
    from drivers.stage.base import AxisLimits
    from drivers.stage.grbl import GrblStage

    s = config.stage
    limits = [AxisLimits(a.name, a.minimum_mm, a.maximum_mm) for a in s.axes]
    return GrblStage(port, axes="".join(a.name for a in s.axes), limits=limits, feed_mm_min=s.feed_mm_min,
                     settle_s=s.settle_s, tolerance_mm=s.tolerance_mm, reply_timeout_s=s.reply_timeout_s)


def _zaber(config: RigConfig, port: str):
    from drivers.stage.zaber import ZaberAxis, ZaberStage

    s = config.stage
    axes = [ZaberAxis(a.name, a.device, a.axis, 1.0 / a.units_per_mm, a.minimum_mm, a.maximum_mm, a.speed_mm_s, a.acceleration_mm_s2) for a in s.axes]
    return ZaberStage(port, axes, settle_s=s.settle_s, tolerance_mm=s.tolerance_mm, reply_timeout_s=s.reply_timeout_s)


def _cia402(config: RigConfig, bus: dict):
    from drivers.stage.cia402 import Cia402Axis, Cia402Stage

    s = config.stage
    axes = [Cia402Axis(a.name, a.node_id, a.units_per_mm, a.minimum_mm, a.maximum_mm, a.speed_mm_s, a.acceleration_mm_s2) for a in s.axes]
    return Cia402Stage(bus, axes, eds=s.eds, settle_s=s.settle_s, tolerance_mm=s.tolerance_mm)


@contextlib.contextmanager
def _open_real_stage(config: RigConfig):
    s = config.stage
    if s.driver == "grbl":
        stage = _grbl(config, s.port)
    elif s.driver == "zaber":
        stage = _zaber(config, s.port)
    else:
        stage = _cia402(config, {"interface": s.can_interface, "channel": s.can_channel})
    with stage:
        yield stage


@contextlib.contextmanager
def _open_stage(config: RigConfig, world, stack: contextlib.ExitStack):
    """(driver, simulator): the simulator of the configured stage, linked to the world, and
    the real driver on it."""
    from fakes.world_link import WorldLink

    s, fake = config.stage, config.fake
    axes = s.axes
    if s.driver in ("fake-grbl", "grbl"):
        from fakes.grbl_sim import GrblSimulator

        travel = [max(abs(a.minimum_mm), abs(a.maximum_mm)) + 10.0 for a in axes] + [300.0] * (3 - len(axes))
        rate = fake.stage_speed_mm_s * 60.0
        sim = stack.enter_context(GrblSimulator(max_travel_mm=travel, max_rate_mm_min=(rate,) * 3,
                                                acceleration_mm_s2=(fake.stage_acceleration_mm_s2,) * 3, listener=WorldLink(world)))
        stage = _grbl(config, sim.port)
    elif s.driver == "zaber":
        from fakes.zaber_sim import ZaberSimulator

        units = np.array([a.units_per_mm for a in axes])
        sim = stack.enter_context(ZaberSimulator(
            devices={a.device: a.axis for a in axes}, limit_max=int(max(a.maximum_mm * u for a, u in zip(axes, units)) + 1),
            speed=fake.stage_speed_mm_s * float(units.min()), acceleration=fake.stage_acceleration_mm_s2 * float(units.min()),
            listener=WorldLink(world, 1.0 / units),
        ))
        stage = _zaber(config, sim.port)
    else:
        from fakes.cia402_sim import Cia402Simulator

        channel = f"dry-run-{id(world)}"
        units = np.array([a.units_per_mm for a in axes])
        sim = stack.enter_context(Cia402Simulator(channel, node_ids=[a.node_id for a in axes], listener=WorldLink(world, 1.0 / units)))
        stage = _cia402(config, {"interface": "virtual", "channel": channel})
    with stage:
        yield stage, sim
