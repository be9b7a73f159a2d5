"""Couples a stage simulator to the simulated world: device positions in, stage mm out."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fakes.world import World


class WorldLink:
    """A listener for the simulators: called with the axis positions in device units
    (GRBL mm, Zaber microsteps, CiA 402 counts), it sets ``world.stage_position_mm`` to
    ``offset_mm + positions * mm_per_unit``, so the fake camera renders from there. A stage
    of fewer than three axes moves the first ones (X, then Y); the rest stay at the offset."""

    def __init__(
        self, world: World, mm_per_unit: Sequence[float] | np.ndarray = (1.0, 1.0, 1.0), offset_mm: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> None:
        self.world = world
        self.mm_per_unit = np.asarray(mm_per_unit, float)
        self.offset_mm = np.asarray(offset_mm, float)

    def __call__(self, positions: np.ndarray) -> None:
        positions = np.asarray(positions, float)
        count = len(positions)
        stage = self.offset_mm.copy()
        stage[:count] += positions * self.mm_per_unit[:count]
        self.world.move_stage(stage)
