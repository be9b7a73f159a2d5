"""Motion plans as data: groups of mutually orthogonal stage translations.

``plan_selfcal`` chooses the groups: directions that maximise the observability figure of
paper 000's Proposition 2 (``calib.selfcal.observability``), within the soft limits, ordered to
keep travel short. A hand-written plan goes through the same checks on load.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from calib import DegenerateMotionError, observability
from calib.selfcal.observability import DEFAULT_MIN_FIGURE
from rig.config import AxisConfig, PlanDefaults
from rig.errors import RigError
from rig.reading import read_text
from rig.storage import write_model_atomic

PLAN_SCHEMA_VERSION = 1
ORTHOGONALITY_TOL_DEG = 0.5


class PlanGroup(BaseModel):
    model_config = ConfigDict(extra="forbid")
    base_mm: list[float]
    moves_mm: list[list[float]] = Field(min_length=2, max_length=3)

    def positions(self) -> list[np.ndarray]:
        base = np.asarray(self.base_mm, float)
        return [base] + [base + np.asarray(m, float) for m in self.moves_mm]


@dataclass(frozen=True)
class PlanStep:
    """One position of a plan: its group (from 1), role, move index (0 for the base) and
    target (mm, stage axes)."""

    group: int
    role: Literal["base", "move"]
    move: int
    target_mm: list[float]


class Plan(BaseModel):
    """A self-calibration plan: each group is a base position and 2 or 3 orthogonal moves
    from it (stage axes, mm)."""

    model_config = ConfigDict(extra="forbid")
    schema_version: int = PLAN_SCHEMA_VERSION
    kind: str = "selfcal"
    axes: list[str]
    groups: list[PlanGroup] = Field(min_length=1)
    observability: float | None = None

    @field_validator("schema_version")
    @classmethod
    def _version(cls, value: int) -> int:
        if value != PLAN_SCHEMA_VERSION:
            raise ValueError(f"plan schema version {value} is not supported (this software reads {PLAN_SCHEMA_VERSION})")
        return value

    def steps(self) -> list[PlanStep]:
        """Every position the acquisition visits, in order."""
        return [
            PlanStep(group_index, "base" if move_index == 0 else "move", move_index, [float(v) for v in position])
            for group_index, group in enumerate(self.groups, start=1)
            for move_index, position in enumerate(group.positions())
        ]

    def save(self, path: str | os.PathLike[str]) -> None:
        write_model_atomic(path, self)


class PlanError(RigError):
    """A plan that must not be run, with the reason."""


def check_plan(plan: Plan, axes: Sequence[AxisConfig]) -> Plan:
    """Axis names, sizes, orthogonality within 0.5 degrees, every position inside the soft
    limits, and the observability of the whole set; raises PlanError naming the group."""
    names = [a.name for a in axes]
    if plan.axes != names:
        case = (
            " (the names differ in case only: axis names are matched exactly)"
            if [a.lower() for a in plan.axes] == [n.lower() for n in names]
            else ""
        )
        raise PlanError(
            f"the plan is for axes {plan.axes}, the rig has {names}{case}; a plan is made for one rig's axes and soft"
            " limits: make one for this rig with 'rig plan selfcal --out plan.json --config' and its rig.toml"
        )
    for number, group in enumerate(plan.groups, start=1):
        if len(group.base_mm) != len(axes) or any(len(m) != len(axes) for m in group.moves_mm):
            raise PlanError(f"group {number}: every position needs {len(axes)} coordinates ({', '.join(names)})")
        for position in group.positions():
            for value, axis in zip(position, axes, strict=False):
                if not axis.minimum_mm <= value <= axis.maximum_mm:
                    raise PlanError(
                        f"group {number}: {axis.name}={value:.3f} mm is outside the soft limits"
                        f" [{axis.minimum_mm:g}, {axis.maximum_mm:g}] mm"
                    )
    try:
        report = observability([_padded(g.moves_mm) for g in plan.groups], orthogonality_tol_deg=ORTHOGONALITY_TOL_DEG)
        report.require()
    except (ValueError, DegenerateMotionError) as error:
        raise PlanError(str(error)) from None
    return plan


def _padded(moves: list[list[float]]) -> np.ndarray:
    """Moves as 3-vectors (a stage with fewer axes moves in a subspace of 3-D)."""
    array = np.asarray(moves, float)
    return np.pad(array, ((0, 0), (0, 3 - array.shape[1])))


def load_plan(path: str | os.PathLike, axes: Sequence[AxisConfig]) -> Plan:
    text = read_text(Path(path), PlanError)
    try:
        plan = Plan.model_validate_json(text)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise PlanError(f"{path}: {where}: {first['msg']}") from None
    return check_plan(plan, axes)


def _random_pair(rng: np.random.Generator, usable: np.ndarray) -> np.ndarray:
    """Two orthogonal unit directions within the span of the usable axes."""
    first = rng.normal(size=3) * usable
    first /= np.linalg.norm(first)
    second = rng.normal(size=3) * usable
    second -= first * (first @ second)
    norm = np.linalg.norm(second)
    if norm < 1e-9:
        return np.array([first, first])
    return np.array([first, second / norm])


# More groups narrow the error bars as 1/sqrt(groups); planning and calibrating 200 already
# take minutes, and 2000 was seen to run for many minutes without a word.
MAX_GROUPS = 200


def plan_selfcal(
    axes: Sequence[AxisConfig], defaults: PlanDefaults, groups: int | None = None, seed: int = 0, candidates: int = 400
) -> Plan:
    """The most observable of ``candidates`` random sets of orthogonal pairs, with lengths
    and base positions that keep every position inside the limits (less a margin)."""
    groups = defaults.groups if groups is None else groups
    if groups < 5:
        raise PlanError(f"{groups} groups requested; at least 5 are needed (8 or more give steady results)")
    if groups > MAX_GROUPS:
        raise PlanError(f"{groups} groups requested; at most {MAX_GROUPS} are planned (beyond 30 the error bars barely narrow)")
    if len(axes) > 3:
        raise PlanError("a stage has at most 3 translation axes")
    low = np.array([a.minimum_mm for a in axes] + [0.0] * (3 - len(axes))) + defaults.margin_mm
    high = np.array([a.maximum_mm for a in axes] + [0.0] * (3 - len(axes))) - defaults.margin_mm
    travel = np.maximum(high - low, 0.0)
    usable = (travel >= defaults.min_move_mm).astype(float)
    rng = np.random.default_rng(seed)
    best, best_figure = None, -1.0
    for _ in range(candidates):
        directions = [_random_pair(rng, usable) for _ in range(groups)]
        try:
            figure = observability(directions, orthogonality_tol_deg=ORTHOGONALITY_TOL_DEG).figure
        except ValueError:
            continue
        if figure > best_figure:
            best, best_figure = directions, figure
    if best is None or best_figure < DEFAULT_MIN_FIGURE:
        moving = [a.name for a, u in zip(axes, usable, strict=True) if u]
        raise PlanError(
            f"no observable plan fits the soft limits: only axes {moving or 'none'} have {defaults.min_move_mm:g} mm of"
            f" travel, and translations confined to {'a plane' if len(moving) == 2 else 'fewer than 3 axes'} cannot fix"
            " all five intrinsics (observability"
            f" {max(best_figure, 0.0):.4f} < {DEFAULT_MIN_FIGURE}); widen the limits or lower plan.min_move_mm"
        )
    centre = (low + high) / 2.0
    plan_groups = []
    for pair in best:
        # The largest length per move (up to max_move_mm) that keeps base, base+m1 and base+m2
        # inside the box when the three points are centred on the box's centre.
        lengths = np.full(2, defaults.max_move_mm)
        for _ in range(60):
            moves = pair * lengths[:, None]
            base = centre - moves.sum(axis=0) / 3.0
            points = np.vstack([base, base + moves])
            if np.all(points >= low - 1e-9) and np.all(points <= high + 1e-9):
                break
            lengths *= 0.95
        else:
            raise PlanError("the soft limits leave no room for the moves; widen them or lower plan.min_move_mm")
        if np.any(lengths < defaults.min_move_mm):
            raise PlanError(
                f"the soft limits only allow moves of {lengths.min():.0f} mm, below plan.min_move_mm"
                f" ({defaults.min_move_mm:g} mm); widen the limits or lower it"
            )
        plan_groups.append((base, moves))
    ordered = _nearest_neighbour_order(plan_groups, start=np.clip(np.zeros(3), low, high))
    dimension = len(axes)
    return Plan(
        axes=[a.name for a in axes],
        groups=[
            PlanGroup(base_mm=base[:dimension].round(3).tolist(), moves_mm=moves[:, :dimension].round(3).tolist())
            for base, moves in ordered
        ],
        observability=round(best_figure, 4),
    )


def _nearest_neighbour_order(groups: list[tuple[np.ndarray, np.ndarray]], start: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Visit the groups greedily, always going to the nearest base next (travel time)."""
    remaining = list(groups)
    ordered, here = [], start
    while remaining:
        nearest = min(range(len(remaining)), key=lambda i: np.linalg.norm(remaining[i][0] - here))
        base, moves = remaining.pop(nearest)
        ordered.append((base, moves))
        here = base + moves[-1]
    return ordered
