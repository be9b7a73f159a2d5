"""Opens the stage and camera a config names, through the device registry: the real
drivers, or the simulator of the same device.

``dry_run`` (and the built-in fake rig) swaps the configured hardware for its simulator, so
the same driver code, plan and session code run against it, and the simulated stage carries
the fake camera through ``fakes.World``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from drivers.camera import Camera
from drivers.stage import Approach, Stage
from fakes.simulator import StageSimulator, WiredOutputs
from fakes.world import Mount, World, default_world
from rig.config import RigConfig
from rig.devices import CAMERA_KINDS, STAGE_KINDS, FakeCameraConfig
from rig.errors import SimError

log = logging.getLogger("rig.hardware")


@dataclass
class Rig:
    stage: Stage
    camera: Camera
    simulator: StageSimulator | None = None  # the stage simulator when simulated (fakes.simulator: faults, at_rest)
    camera_simulator: Any | None = None  # the camera's protocol simulator on a dry run (GenICam)


def simulated_world(config: RigConfig) -> World:
    """The fakes.World behind the fake drivers: the config's world file, or the default
    world centred on the middle of the stage's travel."""
    if config.fake.world:
        return World.load(config.fake.world)
    world = default_world(config.fake.seed)
    centre = [(a.minimum_mm + a.maximum_mm) / 2.0 for a in config.stage.axes] + [0.0] * (3 - len(config.stage.axes))
    world.mount = Mount(rotation_deg=world.mount.rotation_deg, offset_mm=(-centre[0], -centre[1], -centre[2]))
    return world


def camera_config_for(config: RigConfig, dry_run: bool) -> Any:
    """A configured camera is used or fails. On a dry run a camera with a protocol simulator
    (GenICam) is rehearsed on it with its own settings; any other is replaced by the fake
    camera (the config's own fake camera, with its simulated buffer, when it has one)."""
    kind = CAMERA_KINDS[config.camera.driver]
    return config.camera if not dry_run or kind.simulated or kind.simulate is not None else FakeCameraConfig()


def _start_camera(camera_config: Any, world: World | None, dry_run: bool, stack: contextlib.ExitStack) -> tuple[Camera, Any]:
    """The camera itself, or on a dry run its protocol simulator with the real driver on it;
    and that simulator (None for a real camera)."""
    kind = CAMERA_KINDS[camera_config.driver]
    if dry_run and kind.simulate is not None:
        assert world is not None
        return kind.simulate(camera_config, world, stack)
    return kind.open(camera_config, world), None


def _needs_world(camera_config: Any, dry_run: bool) -> bool:
    kind = CAMERA_KINDS[camera_config.driver]
    return kind.simulated or (dry_run and kind.simulate is not None)


def served_simulator(config: RigConfig) -> dict[str, Any] | None:
    """The simulator ``rig sim start`` serves, when one runs for this config's stage kind."""
    from rig.served import running

    record = running()
    return record if record is not None and record["driver"] == config.stage.driver else None


@contextlib.contextmanager
def open_camera(config: RigConfig, dry_run: bool = False, use_served: bool = True) -> Iterator[Camera]:
    """The camera of ``config`` alone (a camera command needs no stage): the fake camera
    sees the simulated world from where its stage stands (the served simulator's, when one runs)."""
    from rig.served import ServedCamera

    camera_config = camera_config_for(config, dry_run)
    camera_kind = CAMERA_KINDS[camera_config.driver]
    served = served_simulator(config) if use_served and camera_kind.simulated else None
    with contextlib.ExitStack() as stack:
        if served is not None:
            camera: Camera = ServedCamera(served)
        else:
            world = simulated_world(config) if _needs_world(camera_config, dry_run) else None
            camera, _ = _start_camera(camera_config, world, dry_run, stack)
        stack.callback(camera.close)
        yield camera


@contextlib.contextmanager
def open_rig(config: RigConfig, dry_run: bool = False, use_served: bool = True) -> Iterator[Rig]:
    """The stage and camera of ``config`` (simulated when its kinds are fakes or
    ``dry_run``: on the simulator ``rig sim start`` serves, when one runs and ``use_served``,
    else on one started for the command), closed on exit."""
    stage_kind = STAGE_KINDS[config.stage.driver]
    simulated = dry_run or stage_kind.always_simulated
    camera_config = camera_config_for(config, dry_run)
    camera_kind = CAMERA_KINDS[camera_config.driver]
    served = served_simulator(config) if simulated and use_served and stage_kind.connect is not None else None
    with contextlib.ExitStack() as stack:
        world, simulator = None, None
        if served is not None:
            # A served machine behaves as hardware does: no simulator to home it by itself.
            assert stage_kind.connect is not None
            stage = stage_kind.connect(config.stage, served["port"])
        else:
            world = simulated_world(config) if simulated or _needs_world(camera_config, dry_run) else None
            if simulated:
                assert world is not None
                stage, simulator = stage_kind.simulate(config.stage, config.fake, world, stack)
            else:
                assert stage_kind.open is not None
                stage = stage_kind.open(config.stage)
        stack.enter_context(stage)
        stage.approach = Approach(config.stage.approach_side, config.stage.approach_overshoot_mm)
        for warning in stage.warnings:
            log.warning(warning)
        if served is not None and camera_kind.simulated:
            from rig.served import ServedCamera

            camera: Camera = ServedCamera(served)
            camera_simulator = None
        else:
            camera, camera_simulator = _start_camera(camera_config, world, dry_run, stack)
        stack.callback(camera.close)
        output = stage_kind.trigger_output(config.stage)
        if output is not None:
            from rig.triggered import StageTriggeredCamera

            if camera_simulator is not None:
                if not isinstance(simulator, WiredOutputs):
                    raise SimError(
                        "the simulator 'rig sim start' serves cannot fire the simulated camera's trigger line:"
                        " stop it (rig sim stop) to rehearse [stage] trigger_output"
                    )
                simulator.output_listeners.append(camera_simulator.on_output)  # the simulated wire
            camera = StageTriggeredCamera(camera, stage, output)
        yield Rig(stage=stage, camera=camera, simulator=simulator, camera_simulator=camera_simulator)
