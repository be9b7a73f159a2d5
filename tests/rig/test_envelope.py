"""Never outside the envelope, before anything moves: random plans and session scripts
against random soft limits. A plan or a script with any statically known position outside
the limits is refused (by ``rig acquire``'s plan check and ``rig run``'s script check) before
a session is created or a byte is sent; one that is accepted keeps every position inside.
What reaches the devices is checked on the wire in tests/drivers/test_envelope.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.config import AxisConfig
from rig.plan import Plan, PlanError, check_plan
from rig.records import SessionError
from rig.scripting import Script, check_script_envelope

# With the 2,000 driver cases of tests/drivers/test_envelope.py: 10,000 in all.
PLAN_EXAMPLES = 5000
SCRIPT_EXAMPLES = 3000


@st.composite
def limits(draw) -> list[AxisConfig]:
    axes = []
    for name in ("x", "y", "z"):
        low = draw(st.floats(-500.0, 400.0, allow_nan=False))
        span = draw(st.floats(1.0, 600.0, allow_nan=False))
        axes.append(AxisConfig(name=name, minimum_mm=low, maximum_mm=low + span))
    return axes


def outside(axes: list[AxisConfig], position) -> bool:
    return any(not a.minimum_mm <= v <= a.maximum_mm for a, v in zip(axes, position, strict=True))


def near_the_limits(rng: np.random.Generator, axes: list[AxisConfig]) -> list[float]:
    """A position inside, on or up to 100 mm beyond the limits: where plans go wrong."""
    position = []
    for axis in axes:
        kind = rng.integers(3)
        if kind == 0:
            position.append(float(rng.choice([axis.minimum_mm, axis.maximum_mm])))
        elif kind == 1:
            position.append(float(rng.uniform(axis.minimum_mm, axis.maximum_mm)))
        else:
            position.append(float(rng.uniform(axis.minimum_mm - 100.0, axis.maximum_mm + 100.0)))
    return position


# Hypothesis draws the limits and a seed; the plan or script is built from the seed with
# numpy, which keeps a case at about a millisecond (drawing every coordinate through
# hypothesis took ten times as long).
@st.composite
def plan_cases(draw):
    axes = draw(limits())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    groups = []
    for _ in range(int(rng.integers(5, 9))):
        first = rng.normal(size=3)
        first /= np.linalg.norm(first)
        second = np.cross(first, rng.normal(size=3))
        second /= np.linalg.norm(second)
        lengths = rng.uniform(10.0, 400.0, size=2)
        groups.append({"base_mm": near_the_limits(rng, axes), "moves_mm": [(first * lengths[0]).tolist(), (second * lengths[1]).tolist()]})
    return axes, Plan.model_validate({"axes": ["x", "y", "z"], "groups": groups})


@settings(max_examples=PLAN_EXAMPLES, deadline=None, derandomize=True)
@given(plan_cases())
def test_a_plan_with_any_position_outside_the_limits_is_refused(case):
    axes, plan = case
    beyond = [position for group in plan.groups for position in group.positions() if outside(axes, position)]
    try:
        check_plan(plan, axes)
    except PlanError as error:
        assert beyond or "outside the soft limits" not in str(error)
        if beyond:
            assert "outside the soft limits" in str(error)
        return
    assert not beyond, f"accepted a plan reaching {beyond[0]}"


@st.composite
def script_cases(draw):
    axes = draw(limits())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))

    def step(depth: int) -> dict:
        kinds = ["move_to", "move_by", "grab", "home", "selfcal_group"] + (["repeat"] if depth < 2 else [])
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == "move_to":
            return {"type": "move_to", "position_mm": near_the_limits(rng, axes)}
        if kind == "move_by":
            return {"type": "move_by", "delta_mm": rng.uniform(-50.0, 50.0, size=3).tolist()}
        if kind == "selfcal_group":
            lengths = rng.uniform(5.0, 80.0, size=2)
            return {
                "type": "selfcal_group",
                "base_mm": near_the_limits(rng, axes),
                "moves_mm": [[lengths[0], 0.0, 0.0], [0.0, lengths[1], 0.0]],
            }
        if kind == "repeat":
            return {"type": "repeat", "count": int(rng.integers(1, 21)), "steps": [step(depth + 1) for _ in range(int(rng.integers(1, 4)))]}
        return {"type": kind}

    return axes, Script.model_validate({"steps": [step(0) for _ in range(int(rng.integers(1, 7)))]})


def known_positions(steps, position, found):
    """Appends to ``found`` every position the script would command that is known before it
    runs (a move_by after a home depends on where homing left the stage, and is the
    driver's to check); returns the position after ``steps`` (None when unknown)."""
    for step in steps:
        if step.type == "home":
            position = None
        elif step.type == "move_to":
            position = np.array(step.position_mm)
            found.append(position)
        elif step.type == "move_by" and position is not None:
            position = position + np.array(step.delta_mm)
            found.append(position)
        elif step.type == "selfcal_group":
            base = np.array(step.base_mm)
            found.append(base)
            for move in step.moves_mm:
                position = base + np.array(move)
                found.append(position)
        elif step.type == "repeat":
            for _ in range(step.count):
                position = known_positions(step.steps, position, found)
    return position


@settings(max_examples=SCRIPT_EXAMPLES, deadline=None, derandomize=True)
@given(script_cases())
def test_a_script_with_a_known_position_outside_the_limits_is_refused_before_anything_moves(case):
    axes, script = case
    commanded: list[np.ndarray] = []
    known_positions(script.steps, None, commanded)
    beyond = [p for p in commanded if outside(axes, p)]
    if beyond:
        with pytest.raises(SessionError, match="outside the soft limits"):
            check_script_envelope(script, axes)
    else:
        check_script_envelope(script, axes)
