"""Cameras: the fake camera rendering the simulated world, and OpenCV's VideoCapture."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import Field

from rig.devices.kinds import CameraKind, Discovery
from rig.devices.models import StrictModel

# The drivers and simulators are imported where a device is opened: reading a session's
# records needs only the configs, and the drivers were a fifth of a second.
if TYPE_CHECKING:
    from drivers.opencv_camera import OpenCVCamera
    from fakes.camera import FakeCamera
    from fakes.world import World


class FakeCameraConfig(StrictModel):
    driver: Literal["fake"] = "fake"
    buffered_frames: int = Field(0, ge=0, le=8, description="simulate a camera whose grabs hand back frames this many grabs old")
    flush_frames: int = Field(0, ge=0, le=16, description="frames taken and dropped before each grab")
    repeat_grabs: list[int] = Field(default_factory=list, description="grabs (from 0) that hand back the previous frame again")


class OpenCVCameraConfig(StrictModel):
    driver: Literal["opencv"]
    source: int | str = Field(description="device index (0), device path, video file or image sequence (img_%04d.png)")
    width_px: int | None = Field(None, gt=0)
    height_px: int | None = Field(None, gt=0)
    exposure: float | None = None
    flush_frames: int = Field(
        4, ge=0, le=16, description="frames taken and dropped before each grab: a USB camera buffers frames from during the move"
    )


def open_fake(config: FakeCameraConfig, world: World | None) -> FakeCamera:
    from fakes.camera import FakeCamera

    if world is None:
        raise ValueError("the fake camera needs the simulated world")
    return FakeCamera(
        world, buffered_frames=config.buffered_frames, flush_frames=config.flush_frames, repeat_grabs=tuple(config.repeat_grabs)
    )


def open_opencv(config: OpenCVCameraConfig, world: World | None) -> OpenCVCamera:
    from drivers.opencv_camera import OpenCVCamera

    # A file or an image sequence holds no stale frames: flushing would skip recorded ones.
    live = isinstance(config.source, int) or str(config.source).startswith("/dev/")
    return OpenCVCamera(config.source, config.width_px, config.height_px, config.exposure, flush_frames=config.flush_frames if live else 0)


FAKE = CameraKind("fake", FakeCameraConfig, open_fake, simulated=True)


def discover_opencv() -> Discovery:
    import glob

    videos = sorted(glob.glob("/dev/video*"))
    return Discovery("opencv", [{"source": video} for video in videos], None if videos else "no video device (/dev/video*) seen")


OPENCV = CameraKind("opencv", OpenCVCameraConfig, open_opencv, discover=discover_opencv)
