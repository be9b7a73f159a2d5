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
class StageRig:
    """The stage alone, for a command that moves or reads it and needs no camera: a user can
    jog a gantry with the camera unplugged."""

    stage: Stage
    simulator: StageSimulator | None = None  # the stage simulator when simulated (fakes.simulator: faults, at_rest)


@dataclass(kw_only=True)
class Rig(StageRig):
    camera: Camera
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


def _served_camera(served: dict[str, Any], camera_config: Any) -> Camera:
    """The camera of the served simulator: its fake camera over a socket, or the camera
    simulator of ``camera_config``'s kind that the real driver connects to (GenICam on the
    loopback interface); SimError when it serves another kind."""
    from rig.served import ServedCamera, served_camera_kind

    kind = CAMERA_KINDS[camera_config.driver]
    if kind.simulated:  # every served simulator serves the fake camera
        return ServedCamera(served)
    if kind.connect is None or served_camera_kind(served) != kind.name:
        raise SimError(
            f"the simulator 'rig sim start' serves has a {served_camera_kind(served)} camera, and this config's is"
            f" {camera_config.driver}: 'rig sim stop', then 'rig sim start --config' with this config"
        )
    return kind.connect(camera_config)


@contextlib.contextmanager
def open_camera(config: RigConfig, dry_run: bool = False, use_served: bool = True) -> Iterator[Camera]:
    """The camera of ``config`` alone (a camera command needs no stage): the fake camera
    sees the simulated world from where its stage stands (the served simulator's, when one runs)."""
    camera_config = camera_config_for(config, dry_run)
    simulated_camera = _needs_world(camera_config, dry_run)
    served = served_simulator(config) if use_served and simulated_camera else None
    with contextlib.ExitStack() as stack:
        if served is not None:
            camera = _served_camera(served, camera_config)
        else:
            world = simulated_world(config) if simulated_camera else None
            camera, _ = _start_camera(camera_config, world, dry_run, stack)
        stack.callback(camera.close)
        yield camera


@dataclass
class _OpenedStage:
    stage: Stage
    simulator: StageSimulator | None
    world: World | None
    served: dict[str, Any] | None


def _open_stage(config: RigConfig, dry_run: bool, use_served: bool, stack: contextlib.ExitStack, world_needed: bool) -> _OpenedStage:
    """The configured stage (its simulator's when simulated: the served one when it runs and
    ``use_served``), entered on ``stack``; the world it moves (made when ``world_needed``
    though the stage is real, for a simulated camera)."""
    stage_kind = STAGE_KINDS[config.stage.driver]
    simulated = dry_run or stage_kind.always_simulated
    served = served_simulator(config) if simulated and use_served and stage_kind.connect is not None else None
    world, simulator = None, None
    if served is not None:
        # A served machine behaves as hardware does: no simulator to home it by itself.
        assert stage_kind.connect is not None
        stage = stage_kind.connect(config.stage, served["port"])
    else:
        world = simulated_world(config) if simulated or world_needed else None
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
    return _OpenedStage(stage, simulator, world, served)


@contextlib.contextmanager
def open_stage(config: RigConfig, dry_run: bool = False, use_served: bool = True) -> Iterator[StageRig]:
    """The stage of ``config`` alone (simulated as ``open_rig``'s), closed on exit."""
    with contextlib.ExitStack() as stack:
        opened = _open_stage(config, dry_run, use_served, stack, world_needed=False)
        yield StageRig(stage=opened.stage, simulator=opened.simulator)


@contextlib.contextmanager
def open_rig(config: RigConfig, dry_run: bool = False, use_served: bool = True) -> Iterator[Rig]:
    """The stage and camera of ``config`` (simulated when its kinds are fakes or
    ``dry_run``: on the simulator ``rig sim start`` serves, when one runs and ``use_served``,
    else on one started for the command), closed on exit."""
    stage_kind = STAGE_KINDS[config.stage.driver]
    camera_config = camera_config_for(config, dry_run)
    with contextlib.ExitStack() as stack:
        opened = _open_stage(config, dry_run, use_served, stack, world_needed=_needs_world(camera_config, dry_run))
        stage, simulator, camera_simulator = opened.stage, opened.simulator, None
        if opened.served is not None and _needs_world(camera_config, dry_run):
            camera = _served_camera(opened.served, camera_config)
        else:
            camera, camera_simulator = _start_camera(camera_config, opened.world, dry_run, stack)
        stack.callback(camera.close)
        output = stage_kind.trigger_output(config.stage)
        if output is not None:
            from rig.triggered import StageTriggeredCamera

            if opened.served is not None and CAMERA_KINDS[camera_config.driver].line_triggered(camera_config):
                from rig.served import trigger_wired

                if not trigger_wired(opened.served):
                    raise SimError(
                        "the simulator 'rig sim start' serves cannot fire the simulated camera's trigger line:"
                        " stop it (rig sim stop) to rehearse [stage] trigger_output"
                    )
            if camera_simulator is not None:
                if not isinstance(simulator, WiredOutputs):
                    raise SimError(f"the {config.stage.driver} simulator cannot fire the simulated camera's trigger line")
                simulator.output_listeners.append(camera_simulator.on_output)  # the simulated wire
            camera = StageTriggeredCamera(camera, stage, output)
        yield Rig(stage=stage, camera=camera, simulator=simulator, camera_simulator=camera_simulator)
