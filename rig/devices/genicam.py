"""Machine-vision cameras through GenICam (GigE Vision, USB3 Vision): the optional Aravis
driver, and on a dry run the same driver talking to a simulated GigE Vision camera on the
loopback interface that shows the simulated world."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from rig.devices.kinds import CameraKind, Discovery
from rig.devices.models import StrictModel

SIMULATED_SERIAL = "SIM0001"

# The drivers and simulators are imported where a device is opened: reading a session's
# records needs only the configs, and the drivers were a fifth of a second.
if TYPE_CHECKING:
    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator
    from fakes.world import World


class GenicamCameraConfig(StrictModel):
    driver: Literal["genicam"]
    serial: str | None = Field(None, min_length=1, description="the camera's serial number (rig camera list shows it)")
    user_id: str | None = Field(None, min_length=1, description="the DeviceUserID written into the camera")
    address: str | None = Field(None, min_length=1, description="a GigE Vision camera's IP address")
    exposure_us: float | None = Field(None, gt=0, description="exposure time; unset leaves the camera's")
    gain_db: float | None = Field(None, description="analogue gain; unset leaves the camera's")
    pixel_format: str = Field("Mono8", description="Mono8, Mono10/12/14/16 (kept as 16-bit), a Bayer*8 or RGB8")
    bayer: Literal["gray", "raw"] = Field("gray", description="a Bayer pattern converted to gray, or kept raw")
    region_px: tuple[int, int, int, int] | None = Field(None, description="region of interest: x, y, width, height")
    trigger: Literal["software", "free-running", "hardware"] = Field(
        "software", description="software: each grab triggers a fresh exposure; hardware: a line fires it"
    )
    trigger_line: str = Field("Line0", description="the input line of a hardware trigger")
    packet_size_bytes: int | None = Field(None, ge=576, le=65000, description="GigE Vision packet size; unset negotiates the largest")
    frame_timeout_s: float = Field(2.0, gt=0, le=60)

    @model_validator(mode="after")
    def one_way_to_find_it(self) -> GenicamCameraConfig:
        chosen = [name for name in ("serial", "user_id", "address") if getattr(self, name) is not None]
        if len(chosen) != 1:
            raise ValueError(f"name the camera by exactly one of serial, user_id and address (given: {', '.join(chosen) or 'none'})")
        return self


def open_genicam(config: GenicamCameraConfig, world: World | None, serial: str | None = None) -> GenicamCamera:
    from drivers.genicam import GenicamCamera

    return GenicamCamera(
        serial=serial or config.serial,
        user_id=None if serial else config.user_id,
        address=None if serial else config.address,
        exposure_us=config.exposure_us,
        gain_db=config.gain_db,
        pixel_format=config.pixel_format,
        region=config.region_px,
        trigger=config.trigger,
        trigger_line=config.trigger_line,
        bayer=config.bayer,
        packet_size=config.packet_size_bytes,
        frame_timeout_s=config.frame_timeout_s,
    )


def simulate_genicam(config: GenicamCameraConfig, world: World, stack: contextlib.ExitStack) -> tuple[GenicamCamera, GenicamSimulator]:
    """The configured camera's settings, on a simulated GigE Vision camera (its serial, or
    SIM0001 for a camera named otherwise) that shows ``world``."""
    simulator = serve_genicam(config, world, stack)
    return connect_served_genicam(config), simulator


def serve_genicam(config: GenicamCameraConfig, world: World, stack: contextlib.ExitStack) -> GenicamSimulator:
    from fakes.genicam_sim import GenicamSimulator

    return stack.enter_context(GenicamSimulator(world, serial=config.serial or SIMULATED_SERIAL))


def connect_served_genicam(config: GenicamCameraConfig) -> GenicamCamera:
    return open_genicam(config, None, serial=config.serial or SIMULATED_SERIAL)


def describe_genicam(camera: GenicamCamera) -> str:
    return f"{camera.model or 'a GenICam camera'}, serial {camera.serial or 'unknown'}"


def genicam_features(device: dict[str, str]) -> list[str]:
    from drivers.genicam import feature_tree

    lines = []
    for feature in feature_tree(device["serial"]):
        indent = "  " * feature.depth
        if feature.kind == "category":
            lines.append(f"{indent}{feature.name}/")
        else:
            shown = "(command)" if feature.kind == "Command" else feature.value if feature.value is not None else "(not readable now)"
            lines.append(f"{indent}{feature.name} = {shown}  [{feature.kind}]")
    return lines


def discover_genicam() -> Discovery:
    from drivers.camera import CameraError
    from drivers.genicam import list_cameras

    try:
        found = list_cameras()
    except CameraError as error:  # Aravis not installed: the other kinds can still be listed
        return Discovery(GENICAM_NAME, note=f"GenICam cameras cannot be listed: {error}")
    if not found:
        return Discovery(
            GENICAM_NAME,
            note="no GenICam camera seen: check its power and cable, and that a GigE camera is on this machine's subnet (docs/hardware.md)",
        )
    devices = [{"vendor": c.vendor, "model": c.model, "serial": c.serial, "address": c.address, "protocol": c.protocol} for c in found]
    return Discovery(GENICAM_NAME, devices)


def waits_on_its_line(config: GenicamCameraConfig) -> bool:
    return config.trigger == "hardware"


GENICAM_NAME = "genicam"
GENICAM = CameraKind(
    GENICAM_NAME,
    GenicamCameraConfig,
    open_genicam,
    simulate=simulate_genicam,
    discover=discover_genicam,
    waits_on_line=waits_on_its_line,
    serve=serve_genicam,
    connect=connect_served_genicam,
    describe=describe_genicam,
    features=genicam_features,
)
