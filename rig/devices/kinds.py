"""What a device kind is: its config model, how to open the real device, how to simulate it,
how to find the devices of its kind, which of its config keys say where a device is and
which say what it is, and what it can do (as data, so no caller asks a driver's class)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from pydantic import BaseModel

from rig.devices.models import FakeRigConfig

ConfigT = TypeVar("ConfigT", bound=BaseModel)

if TYPE_CHECKING:
    from drivers.camera import Camera
    from drivers.stage import Stage
    from fakes.simulator import StageSimulator
    from fakes.world import World


@dataclass(frozen=True)
class Discovery:
    """What a kind found on this machine: each device as the config keys that would name it in
    ``[camera]`` (with what else it tells, for a person to tell them apart), and, when it
    could not look or found nothing, why and what to check."""

    kind: str
    devices: list[dict[str, str]] = field(default_factory=list)
    note: str | None = None


@dataclass(frozen=True)
class StageKind(Generic[ConfigT]):
    """``open(config)`` connects the real driver (None for a kind with no hardware behind
    it: the built-in fake rig); ``simulate(config, fake, world, stack)`` starts the protocol
    simulator of the same device (moving ``world``), connects the real driver to it, and
    returns (driver, simulator); ``serve`` and ``connect`` split that in two for a simulator that
    outlives the command (``rig sim start``).

    ``location_keys`` are the config keys that say where the device is plugged in (a port, a
    CAN channel): a session resumes on another port, so they are not part of what the session
    records as its hardware. Every other key is: a stage addressed by its serial number
    resumes only on that stage.
    ``pulses_output`` reads the output the config wires to a camera's trigger line, for a kind
    whose driver can pulse one (it then implements ``drivers.stage.base.PulsesOutput``)."""

    name: str
    config: type[ConfigT]
    open: Callable[[ConfigT], Stage] | None
    simulate: Callable[[ConfigT, FakeRigConfig, World, contextlib.ExitStack], tuple[Stage, StageSimulator]]
    # For `rig sim start`: the simulator alone, on a port other processes can open (None for a
    # kind whose simulator lives on an in-process bus), and the driver connected to that port.
    serve: Callable[[ConfigT, FakeRigConfig, World, contextlib.ExitStack], Any] | None = None
    connect: Callable[[ConfigT, str], Stage] | None = None
    location_keys: tuple[str, ...] = ()
    pulses_output: Callable[[ConfigT], str | None] | None = None

    def trigger_output(self, config: ConfigT) -> str | None:
        return None if self.pulses_output is None else self.pulses_output(config)

    @property
    def always_simulated(self) -> bool:
        return self.open is None


@dataclass(frozen=True)
class CameraKind(Generic[ConfigT]):
    """``open(config, world)`` gives the camera; ``world`` is the simulated world, which only
    ``simulated`` kinds (the fake camera) use. ``simulate(config, world, stack)``, for a kind
    that has a protocol simulator, starts it (showing ``world``, stopped by ``stack``),
    connects the real driver to it, and returns (driver, simulator); a dry run of a kind
    without one uses the fake camera. ``discover()`` finds the devices of this kind the
    machine sees (None for a kind with nothing to find); ``waits_on_line(config)`` is whether
    the config has the camera wait on a trigger line, for a kind whose driver can (its
    cameras then implement ``drivers.camera.LineTriggered``). ``serve`` and ``connect`` split
    ``simulate`` in two for a simulator that outlives the command (``rig sim start``)."""

    name: str
    config: type[ConfigT]
    open: Callable[[ConfigT, World | None], Camera]
    simulated: bool = False
    simulate: Callable[[ConfigT, World, contextlib.ExitStack], tuple[Camera, Any]] | None = None
    discover: Callable[[], Discovery] | None = None
    waits_on_line: Callable[[ConfigT], bool] | None = None
    # For `rig sim start`: the protocol simulator alone, in the served process (showing the
    # world its stage moves, stopped by the stack), and the real driver on it from a command.
    serve: Callable[[ConfigT, World, contextlib.ExitStack], Any] | None = None
    connect: Callable[[ConfigT], Camera] | None = None
    # What an opened camera of this kind says it is (vendor, model, serial), for a probe.
    describe: Callable[[Any], str] | None = None
    # A found device's settings as lines of text (GenICam's feature tree), from the keys its
    # discovery gave it, for `rig camera list --features`.
    features: Callable[[dict[str, str]], list[str]] | None = None

    def line_triggered(self, config: ConfigT) -> bool:
        return self.waits_on_line is not None and self.waits_on_line(config)
