"""Cameras: the fake camera rendering the simulated world, and OpenCV's VideoCapture."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from drivers.opencv_camera import OpenCVCamera
from fakes.camera import FakeCamera
from fakes.world import World
from rig.devices.kinds import CameraKind
from rig.devices.models import StrictModel


class FakeCameraConfig(StrictModel):
    driver: Literal["fake"] = "fake"


class OpenCVCameraConfig(StrictModel):
    driver: Literal["opencv"]
    source: int | str = Field(description="device index (0), device path, video file or image sequence (img_%04d.png)")
    width_px: int | None = Field(None, gt=0)
    height_px: int | None = Field(None, gt=0)
    exposure: float | None = None


def open_fake(config: FakeCameraConfig, world: World | None) -> FakeCamera:
    if world is None:
        raise ValueError("the fake camera needs the simulated world")
    return FakeCamera(world)


def open_opencv(config: OpenCVCameraConfig, world: World | None) -> OpenCVCamera:
    return OpenCVCamera(config.source, config.width_px, config.height_px, config.exposure)


FAKE = CameraKind("fake", FakeCameraConfig, open_fake, simulated=True)
OPENCV = CameraKind("opencv", OpenCVCameraConfig, open_opencv)
