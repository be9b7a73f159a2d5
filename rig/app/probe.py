"""``rig config check --probe``: open the configured stage and camera and say what answered,
without moving anything (a GRBL controller is soft-reset as every connection does, after a
feed hold if it was moving; nothing is homed, unlocked or moved)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.camera import CameraError
from drivers.stage import StageError
from rig.config import RigConfig
from rig.errors import SimError

NAMING_KEYS = ("serial", "user_id", "address", "source")


@dataclass(frozen=True)
class ProbeLine:
    device: str  # "stage" or "camera"
    answered: bool
    said: str


def probe(config: RigConfig, dry_run: bool = False) -> list[ProbeLine]:
    """What the configured stage and camera say they are (their simulators' on a dry run)."""
    return [_probe_stage(config, dry_run), _probe_camera(config, dry_run)]


def _probe_stage(config: RigConfig, dry_run: bool) -> ProbeLine:
    from rig.hardware import open_stage

    where = getattr(config.stage, "port", None) or getattr(config.stage, "can_channel", None) or "the built-in simulator"
    try:
        with open_stage(config, dry_run=dry_run) as rig:
            identity, status = rig.stage.identity(), rig.stage.status()
    except (StageError, SimError, OSError) as error:
        return ProbeLine("stage", False, f"{config.stage.driver} on {where}: no answer: {error}")
    homed = "homed" if status.homed else "not homed"
    alarm = f", alarm: {status.alarm}" if status.alarm else ""
    position = np.round(status.position_mm, 3).tolist()
    return ProbeLine("stage", True, f"{config.stage.driver} on {where}: {identity}; {status.state}, {homed} at {position} mm{alarm}")


def _probe_camera(config: RigConfig, dry_run: bool) -> ProbeLine:
    from rig.devices import CAMERA_KINDS
    from rig.hardware import camera_config_for, open_camera

    kind = CAMERA_KINDS[camera_config_for(config, dry_run).driver]
    # Which camera the config names, so that a camera that does not answer is named too.
    named = ", ".join(f"{key} {value}" for key in NAMING_KEYS if (value := getattr(config.camera, key, None)) is not None)
    name = config.camera.driver + (f" ({named})" if named else "")
    if kind.name != config.camera.driver:
        name += f", the {kind.name} camera standing in on a dry run"
    try:
        with open_camera(config, dry_run=dry_run) as camera:
            frame = camera.grab()
            identity = kind.describe(camera) if kind.describe is not None else str(frame.metadata.get("camera_id", kind.name))
    except (CameraError, SimError, OSError) as error:
        return ProbeLine("camera", False, f"{name}: no answer: {error}")
    height, width = frame.image.shape[:2]
    return ProbeLine("camera", True, f"{name}: {identity}; a {width}x{height} {frame.image.dtype} frame")
