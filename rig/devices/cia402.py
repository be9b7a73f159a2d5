"""CANopen CiA 402 stages: one drive per axis on a CAN bus."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from rig.devices.kinds import StageKind
from rig.devices.models import AxisConfig, FakeRigConfig, StageCommon, existing_file

# The drivers and simulators are imported where a device is opened: reading a session's
# records needs only the configs, and the drivers were a fifth of a second.
if TYPE_CHECKING:
    from drivers.stage.cia402 import Cia402Stage
    from fakes.cia402_sim import Cia402Simulator
    from fakes.world import World


class Cia402AxisConfig(AxisConfig):
    node_id: int = Field(ge=1, le=127, description="the drive's CANopen node id")
    units_per_mm: float = Field(gt=0, description="encoder counts per mm")


class Cia402StageConfig(StageCommon):
    driver: Literal["cia402"]
    can_interface: str = Field("socketcan", description="python-can interface")
    can_channel: str = Field(description="CAN channel, e.g. can0")
    eds: str | None = Field(None, description="the drives' EDS file; the generic CiA 402 one when omitted")
    axes: list[Cia402AxisConfig] = Field(min_length=1, max_length=3)

    _eds_exists = field_validator("eds")(existing_file("the EDS file", "give the drives' EDS, or leave eds out for the generic one"))


# Each poll is an SDO round trip that already takes milliseconds: no extra wait.
CIA402_POLL_INTERVAL_S = 0.0


def _connect(config: Cia402StageConfig, bus: dict[str, Any]) -> Cia402Stage:
    from drivers.stage.cia402 import Cia402Axis, Cia402Stage

    axes = [
        Cia402Axis(a.name, a.node_id, a.units_per_mm, a.minimum_mm, a.maximum_mm, a.speed_mm_s, a.acceleration_mm_s2) for a in config.axes
    ]
    poll_s = CIA402_POLL_INTERVAL_S if config.poll_interval_s is None else config.poll_interval_s
    return Cia402Stage(bus, axes, eds=config.eds, settle_s=config.settle_s, tolerance_mm=config.tolerance_mm, poll_interval_s=poll_s)


def open_cia402(config: Cia402StageConfig) -> Cia402Stage:
    return _connect(config, {"interface": config.can_interface, "channel": config.can_channel})


def simulate_cia402(
    config: Cia402StageConfig, fake: FakeRigConfig, world: World, stack: contextlib.ExitStack
) -> tuple[Cia402Stage, Cia402Simulator]:
    from fakes.cia402_sim import Cia402Simulator
    from fakes.world_link import WorldLink

    channel = f"dry-run-{id(world)}"  # a virtual bus of its own for every simulated rig
    units = np.array([a.units_per_mm for a in config.axes])
    simulator = stack.enter_context(
        Cia402Simulator(channel, node_ids=[a.node_id for a in config.axes], listener=WorldLink(world, 1.0 / units))
    )
    return _connect(config, {"interface": "virtual", "channel": channel}), simulator


# The CAN adapter's channel is where the drives are; their node ids are which drives they are.
CIA402 = StageKind("cia402", Cia402StageConfig, open_cia402, simulate_cia402, location_keys=("can_channel",))
