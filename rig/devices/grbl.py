"""GRBL stages: the real controller on a serial port, and the built-in fake rig (its simulator)."""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from rig.devices.kinds import StageKind
from rig.devices.models import AxisConfig, FakeRigConfig, StageCommon, default_axes

# The drivers and simulators are imported where a device is opened: reading a session's
# records needs only the configs, and the drivers were a fifth of a second.
if TYPE_CHECKING:
    from drivers.stage.grbl import GrblStage
    from fakes.grbl_sim import GrblSimulator
    from fakes.world import World


class _GrblFields(StageCommon):
    axes: list[AxisConfig] = Field(default_factory=default_axes, min_length=1, max_length=3)
    feed_mm_min: float | None = Field(None, gt=0, le=1e6, description="feed rate; the slowest axis's max rate ($11x) when omitted")
    baud_rate: int = Field(115200, gt=0, description="the serial line's rate: 115200 for GRBL 0.9 and 1.1, 9600 for 0.8")
    trigger_output: Literal["M7", "M8"] | None = Field(
        None, description="a coolant output (M8 flood, M7 mist) wired to the camera's trigger line, pulsed after each settle"
    )

    @model_validator(mode="after")
    def _grbl_axis_names(self) -> _GrblFields:
        # GRBL 1.1 moves X, Y and Z, in that order; any other letter is a G-code error.
        expected = ["X", "Y", "Z"][: len(self.axes)]
        if [axis.name for axis in self.axes] != expected:
            raise ValueError(f"GRBL's axes are {', '.join(expected)} in that order, got {[axis.name for axis in self.axes]}")
        return self


class GrblStageConfig(_GrblFields):
    driver: Literal["grbl"]
    port: str = Field(description="serial port or serial_for_url URL, e.g. /dev/ttyUSB0")


class FakeGrblStageConfig(_GrblFields):
    """The built-in fake rig: the GRBL simulator on a pseudo-terminal, always."""

    driver: Literal["fake-grbl"] = "fake-grbl"


# GRBL's interface documentation advises at most about 5 status queries a second; its
# simulator has no such limit, so the fake rig polls faster and rehearses quicker.
GRBL_POLL_INTERVAL_S = 0.2
SIMULATOR_POLL_INTERVAL_S = 0.02


def state_directory() -> Path:
    """What rig keeps between commands (homed markers, a served simulator): the user's state directory."""
    return Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "activecal"


def homed_marker(port: str) -> Path:
    """Where a real controller's "homed in this controller session" is kept between rig
    commands (each command is a new connection)."""
    return state_directory() / ("grbl-" + re.sub(r"[^A-Za-z0-9._-]", "_", port) + ".homed")


def _connect(config: _GrblFields, port: str, marker: Path | None = None) -> GrblStage:
    from drivers.stage.base import AxisLimits
    from drivers.stage.grbl import GrblStage

    limits = [AxisLimits(a.name, a.minimum_mm, a.maximum_mm) for a in config.axes]
    default_poll_s = SIMULATOR_POLL_INTERVAL_S if isinstance(config, FakeGrblStageConfig) else GRBL_POLL_INTERVAL_S
    return GrblStage(
        port,
        axes="".join(a.name for a in config.axes),
        limits=limits,
        feed_mm_min=config.feed_mm_min,
        settle_s=config.settle_s,
        tolerance_mm=config.tolerance_mm,
        reply_timeout_s=config.reply_timeout_s,
        poll_interval_s=default_poll_s if config.poll_interval_s is None else config.poll_interval_s,
        baudrate=config.baud_rate,
        homed_marker=marker,
    )


def open_grbl(config: GrblStageConfig) -> GrblStage:
    return _connect(config, config.port, homed_marker(config.port))


def simulate_grbl(config: _GrblFields, fake: FakeRigConfig, world: World, stack: contextlib.ExitStack) -> tuple[GrblStage, GrblSimulator]:
    simulator = serve_grbl(config, fake, world, stack)
    return _connect(config, simulator.port), simulator


def connect_served_grbl(config: _GrblFields, port: str) -> GrblStage:
    """The driver on a served simulator's pty: homed in an earlier command counts, as on hardware."""
    return _connect(config, port, homed_marker(port))


def serve_grbl(config: _GrblFields, fake: FakeRigConfig, world: World, stack: contextlib.ExitStack) -> GrblSimulator:
    from fakes.grbl_sim import GrblSimulator
    from fakes.world_link import WorldLink

    # The simulator's machine space covers the soft limits with 10 mm to spare on each axis.
    travel = [max(abs(a.minimum_mm), abs(a.maximum_mm)) + 10.0 for a in config.axes] + [300.0] * (3 - len(config.axes))
    rate = fake.stage_speed_mm_s * 60.0
    simulator = stack.enter_context(
        GrblSimulator(
            max_travel_mm=travel,
            max_rate_mm_min=(rate,) * 3,
            acceleration_mm_s2=(fake.stage_acceleration_mm_s2,) * 3,
            listener=WorldLink(world),
        )
    )
    return simulator


def trigger_output(config: _GrblFields) -> str | None:
    return config.trigger_output


GRBL = StageKind(
    "grbl",
    GrblStageConfig,
    open_grbl,
    simulate_grbl,
    serve_grbl,
    connect_served_grbl,
    location_keys=("port",),
    pulses_output=trigger_output,
)
FAKE_GRBL = StageKind("fake-grbl", FakeGrblStageConfig, None, simulate_grbl, serve_grbl, connect_served_grbl, pulses_output=trigger_output)
