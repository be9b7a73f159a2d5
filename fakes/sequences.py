"""Simulated captured sequences: seeded orthogonal translation groups rendered by the fake
camera. A stand-in for the planner and acquisition sessions in tests, benchmarks and demos."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calib.selfcal.observability import observability
from calib.selfcal.sequence import CapturedFrame
from fakes.camera import FakeCamera
from fakes.point_scene import random_orthogonal_directions
from fakes.world import World


@dataclass(frozen=True)
class TranslationGroupPlan:
    """A base stage position (3,) mm and the moves (M, 3) mm from it."""

    base_mm: np.ndarray
    moves_mm: np.ndarray


def random_translation_groups(
    count: int,
    seed: int | np.random.Generator = 0,
    group_size: int = 2,
    length_range_mm: tuple[float, float] = (100.0, 250.0),
    base_spread_mm: float = 100.0,
    min_figure: float = 0.15,
) -> list[TranslationGroupPlan]:
    """``count`` groups of mutually orthogonal moves in random directions, redrawn until the
    observability figure of ``calib.selfcal.observability`` reaches ``min_figure``."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    for _ in range(1000):
        directions = [random_orthogonal_directions(rng, group_size) for _ in range(count)]
        if observability(directions).figure >= min_figure:
            break
    plans = []
    for group_directions in directions:
        lengths = rng.uniform(*length_range_mm, size=len(group_directions))
        base = rng.uniform(-base_spread_mm, base_spread_mm, size=3)
        plans.append(TranslationGroupPlan(base, group_directions * lengths[:, None]))
    return plans


def render_sequence(
    world: World,
    plans: list[TranslationGroupPlan],
    camera: FakeCamera | None = None,
    exposure: Callable[[int, int], float] | None = None,
) -> list[CapturedFrame]:
    """Move the fake stage through every group and grab a frame at each position;
    ``exposure(group, step)`` (groups from 1, step 0 the base) sets each frame's exposure."""
    camera = camera or FakeCamera(world)
    frames = []
    index = 0
    for group, plan in enumerate(plans, start=1):
        positions = [plan.base_mm] + [plan.base_mm + move for move in plan.moves_mm]
        for step, position in enumerate(positions):
            world.move_stage(position)
            if exposure is not None:
                camera.exposure = exposure(group, step)
            grabbed = camera.grab()
            frames.append(
                CapturedFrame(
                    image=grabbed.image,
                    stage_position_mm=np.asarray(grabbed.metadata["stage_position_mm"]),
                    group=group,
                    role="base" if step == 0 else "move",
                    name=f"frame {index}",
                )
            )
            index += 1
    return frames
