"""The device registry: the only place that lists device kinds.

Each kind is a name, its pydantic config model (a member of the stage or camera section's
union, discriminated by ``driver``), how to open the real device and how to simulate it, how
to discover its devices, which config keys are only where a device is plugged in, and its
capabilities (``rig.devices.kinds``). Adding a driver is one module here and its kind
in the lists below.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from rig.devices.cameras import FAKE, OPENCV, FakeCameraConfig, OpenCVCameraConfig
from rig.devices.cia402 import CIA402, Cia402AxisConfig, Cia402StageConfig
from rig.devices.genicam import GENICAM, GenicamCameraConfig
from rig.devices.grbl import FAKE_GRBL, GRBL, FakeGrblStageConfig, GrblStageConfig
from rig.devices.kinds import CameraKind, Discovery, StageKind
from rig.devices.models import AxisConfig, FakeRigConfig, StrictModel
from rig.devices.zaber import ZABER, ZaberAxisConfig, ZaberStageConfig

STAGE_KINDS: dict[str, StageKind[Any]] = {kind.name: kind for kind in (FAKE_GRBL, GRBL, CIA402, ZABER)}
CAMERA_KINDS: dict[str, CameraKind[Any]] = {kind.name: kind for kind in (FAKE, OPENCV, GENICAM)}

StageConfig = Annotated[FakeGrblStageConfig | GrblStageConfig | Cia402StageConfig | ZaberStageConfig, Field(discriminator="driver")]
CameraConfig = Annotated[FakeCameraConfig | OpenCVCameraConfig | GenicamCameraConfig, Field(discriminator="driver")]

DEFAULT_STAGE_DRIVER = FAKE_GRBL.name
DEFAULT_CAMERA_DRIVER = FAKE.name
DEFAULT_WAND_CAMERA_DRIVER = OPENCV.name

__all__ = [
    "CAMERA_KINDS",
    "DEFAULT_CAMERA_DRIVER",
    "DEFAULT_STAGE_DRIVER",
    "DEFAULT_WAND_CAMERA_DRIVER",
    "STAGE_KINDS",
    "AxisConfig",
    "CameraConfig",
    "CameraKind",
    "Cia402AxisConfig",
    "Cia402StageConfig",
    "Discovery",
    "FakeCameraConfig",
    "FakeGrblStageConfig",
    "FakeRigConfig",
    "GrblStageConfig",
    "OpenCVCameraConfig",
    "StageConfig",
    "StageKind",
    "StrictModel",
    "ZaberAxisConfig",
    "ZaberStageConfig",
]
