"""What a device kind is: its config model, how to open the real device, how to simulate it."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from pydantic import BaseModel

from rig.devices.models import FakeRigConfig

ConfigT = TypeVar("ConfigT", bound=BaseModel)

if TYPE_CHECKING:
    from drivers.camera import Camera
    from drivers.stage import Stage
    from fakes.world import World


@dataclass(frozen=True)
class StageKind(Generic[ConfigT]):
    """``open(config)`` connects the real driver (None for a kind with no hardware behind
    it: the built-in fake rig); ``simulate(config, fake, world, stack)`` starts the protocol
    simulator of the same device (moving ``world``), connects the real driver to it, and
    returns (driver, simulator); ``serve`` and ``connect`` split that in two for a simulator that
    outlives the command (``rig sim start``)."""

    name: str
    config: type[ConfigT]
    open: Callable[[ConfigT], Stage] | None
    simulate: Callable[[ConfigT, FakeRigConfig, World, contextlib.ExitStack], tuple[Stage, Any]]
    # For `rig sim start`: the simulator alone, on a port other processes can open (None for a
    # kind whose simulator lives on an in-process bus), and the driver connected to that port.
    serve: Callable[[ConfigT, FakeRigConfig, World, contextlib.ExitStack], Any] | None = None
    connect: Callable[[ConfigT, str], Stage] | None = None

    @property
    def always_simulated(self) -> bool:
        return self.open is None


@dataclass(frozen=True)
class CameraKind(Generic[ConfigT]):
    """``open(config, world)`` gives the camera; ``world`` is the simulated world, which only
    ``simulated`` kinds (the fake camera) use. ``simulate(config, world, stack)``, for a kind
    that has a protocol simulator, starts it (showing ``world``, stopped by ``stack``),
    connects the real driver to it, and returns (driver, simulator); a dry run of a kind
    without one uses the fake camera."""

    name: str
    config: type[ConfigT]
    open: Callable[[ConfigT, World | None], Camera]
    simulated: bool = False
    simulate: Callable[[ConfigT, World, contextlib.ExitStack], tuple[Camera, Any]] | None = None
