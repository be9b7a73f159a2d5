"""What every stage simulator is to the code that rehearses with it: the protocol the fault
matrix, the session tests and ``rig.hardware`` use instead of a simulator's internals."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class StageSimulator(Protocol):
    """A protocol-level simulator of a stage controller, moving a ``fakes.World``.

    ``inject(fault, **options)`` makes the device misbehave as a real one does (each simulator
    lists its faults and their options in its own docstring; an unknown fault is a ValueError);
    ``at_rest()`` is whether the simulated mechanism has stopped, by its own state, not by
    what a driver was told; ``close()`` stops it."""

    def inject(self, fault: str, **options: Any) -> None: ...

    def at_rest(self) -> bool: ...

    def close(self) -> None: ...


@runtime_checkable
class WiredOutputs(Protocol):
    """A simulated controller whose outputs can be wired to a simulated camera's trigger line:
    each listener is told of every change as (output, on)."""

    output_listeners: list[Callable[[str, bool], None]]
