"""Zaber ASCII stages: one Zaber axis per stage axis, on a serial port."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from rig.devices.kinds import StageKind
from rig.devices.models import AxisConfig, FakeRigConfig, StageCommon

# The drivers and simulators are imported where a device is opened: reading a session's
# records needs only the configs, and the drivers were a fifth of a second.
if TYPE_CHECKING:
    from drivers.stage.zaber import ZaberStage
    from fakes.world import World
    from fakes.zaber_sim import ZaberSimulator


class ZaberAxisConfig(AxisConfig):
    device: int = Field(ge=1, le=99, description="the device's address on the daisy chain")
    axis: int = Field(1, ge=1, description="the axis number on that device")
    units_per_mm: float = Field(gt=0, description="microsteps per mm")


class ZaberStageConfig(StageCommon):
    driver: Literal["zaber"]
    port: str = Field(description="serial port or serial_for_url URL, e.g. /dev/ttyUSB0")
    axes: list[ZaberAxisConfig] = Field(min_length=1, max_length=3)


ZABER_POLL_INTERVAL_S = 0.01


def _connect(config: ZaberStageConfig, port: str) -> ZaberStage:
    from drivers.stage.zaber import ZaberAxis, ZaberStage

    axes = [
        ZaberAxis(a.name, a.device, a.axis, 1.0 / a.units_per_mm, a.minimum_mm, a.maximum_mm, a.speed_mm_s, a.acceleration_mm_s2)
        for a in config.axes
    ]
    return ZaberStage(
        port,
        axes,
        settle_s=config.settle_s,
        tolerance_mm=config.tolerance_mm,
        reply_timeout_s=config.reply_timeout_s,
        poll_interval_s=ZABER_POLL_INTERVAL_S if config.poll_interval_s is None else config.poll_interval_s,
    )


def open_zaber(config: ZaberStageConfig) -> ZaberStage:
    return _connect(config, config.port)


def simulate_zaber(
    config: ZaberStageConfig, fake: FakeRigConfig, world: World, stack: contextlib.ExitStack
) -> tuple[ZaberStage, ZaberSimulator]:
    simulator = serve_zaber(config, fake, world, stack)
    return _connect(config, simulator.port), simulator


def serve_zaber(config: ZaberStageConfig, fake: FakeRigConfig, world: World, stack: contextlib.ExitStack) -> ZaberSimulator:
    from fakes.world_link import WorldLink
    from fakes.zaber_sim import ZaberSimulator

    axes = config.axes
    units = np.array([a.units_per_mm for a in axes])
    simulator = stack.enter_context(
        ZaberSimulator(
            devices={a.device: a.axis for a in axes},
            limit_max=int(max(a.maximum_mm * u for a, u in zip(axes, units, strict=True)) + 1),
            speed=fake.stage_speed_mm_s * float(units.min()),
            acceleration=fake.stage_acceleration_mm_s2 * float(units.min()),
            listener=WorldLink(world, 1.0 / units),
        )
    )
    return simulator


ZABER = StageKind("zaber", ZaberStageConfig, open_zaber, simulate_zaber, serve_zaber, _connect, location_keys=("port",))
