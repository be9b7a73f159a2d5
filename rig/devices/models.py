"""Config models every device kind shares: the strict base, an axis, the stage's common
fields, and the simulated world behind the fakes."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


def existing_file(what: str, remedy: str) -> Any:
    """A field validator for an optional path that must name a file (the config's world, the
    drives' EDS): ValueError saying which, and what to give instead."""

    def check(cls: type, value: str | None) -> str | None:
        if value is not None and not Path(value).is_file():
            raise ValueError(f"{what} {value} does not exist ({remedy})")
        return value

    return classmethod(check)


class StrictModel(BaseModel):
    """A config section: unknown keys are errors (a misspelt key must not be ignored), and so
    is any number that is not finite (nan or inf would pass every range check)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class AxisConfig(StrictModel):
    """One stage axis: its name and soft limits (mm), checked before any byte is sent."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,15}$", description="letters, digits, _; a letter first")
    minimum_mm: float = Field(ge=-1e5, le=1e5)
    maximum_mm: float = Field(ge=-1e5, le=1e5)
    speed_mm_s: float = Field(50.0, gt=0, le=1e4, description="profile speed (cia402, zaber); grbl reads its own $110-$112")
    acceleration_mm_s2: float = Field(500.0, gt=0, le=1e6, description="profile acceleration (cia402, zaber); grbl reads $120-$122")

    @model_validator(mode="after")
    def _ordered(self) -> AxisConfig:
        if self.minimum_mm >= self.maximum_mm:
            raise ValueError(f"minimum_mm ({self.minimum_mm}) must be below maximum_mm ({self.maximum_mm})")
        return self


def default_axes() -> list[AxisConfig]:
    """X, Y, Z over [-300, 0] mm: GRBL's machine space after homing on the fake rig."""
    return [AxisConfig(name=n, minimum_mm=-300.0, maximum_mm=0.0) for n in "XYZ"]


Triple = tuple[float, float, float]


class StageGeometryConfig(StrictModel):
    """``[stage.geometry]``: the stage's true axis map and what is not known of it.

    The axis map is given either as squareness angles (XY, XZ, YZ: the deviation from 90
    degrees, positive when the pair's angle is below 90) and scale errors per axis, or as a
    full 3x3 ``matrix`` (true displacement = matrix @ reported). The default is the ideal stage,
    known to the stated 1-sigma uncertainties below: measure it with ``rig stage
    check-geometry`` to do better.
    """

    squareness_deg: Triple = (0.0, 0.0, 0.0)
    scale_error_percent: Triple = (0.0, 0.0, 0.0)
    matrix: tuple[Triple, Triple, Triple] | None = Field(None, description="instead of squareness_deg and scale_error_percent")
    squareness_sigma_deg: Triple = Field((0.05, 0.05, 0.05), description="1-sigma of each squareness angle")
    scale_sigma_percent: Triple = Field((0.05, 0.05, 0.05), description="1-sigma of each axis's scale")
    repeatability_mm: float = Field(0.01, ge=0, description="1-sigma of a position along each axis, approached as the rig approaches it")
    rotation_sigma_deg: float = Field(
        0.001, ge=0, description="1-sigma of the camera's tilt about each axis from frame to frame (error motion)"
    )

    @model_validator(mode="after")
    def _one_description(self) -> StageGeometryConfig:
        if self.matrix is not None and (any(self.squareness_deg) or any(self.scale_error_percent)):
            raise ValueError("give the axis map as matrix or as squareness_deg and scale_error_percent, not both")
        return self


class StageCommon(StrictModel):
    """What every stage section has besides its driver and axes."""

    settle_s: float = Field(0.05, ge=0, le=60, description="wait after every move before a frame is grabbed")
    tolerance_mm: float = Field(0.005, gt=0, le=10, description="the read-back must be this close to the target")
    reply_timeout_s: float = Field(2.0, gt=0, le=600)
    poll_interval_s: float | None = Field(
        None, ge=0, le=5, description="status polling during moves, s; the driver's default when omitted (docs/config.md)"
    )
    approach: Literal["positive", "negative", "any"] = Field(
        "positive", description="the side every target is reached from on every axis (backlash); any for a closed-loop stage"
    )
    approach_overshoot_mm: float = Field(1.0, gt=0, description="how far past a target an axis goes to arrive from that side")
    geometry: StageGeometryConfig = Field(default_factory=StageGeometryConfig)

    @property
    def approach_side(self) -> int:
        return {"positive": 1, "negative": -1, "any": 0}[self.approach]

    @model_validator(mode="after")
    def _unique_axis_names(self) -> StageCommon:
        names = [axis.name for axis in getattr(self, "axes", [])]
        if len(set(names)) != len(names):
            raise ValueError(f"axis names must be unique, got {names}")
        return self


class FakeRigConfig(StrictModel):
    """The simulated world behind the fakes (used by the fake drivers and --dry-run)."""

    world: str | None = Field(None, description="a world file (fakes.World JSON); the default world when omitted")
    seed: int = Field(0, ge=0, lt=2**32)
    stage_speed_mm_s: float = Field(2000.0, gt=0, le=1e5)
    stage_acceleration_mm_s2: float = Field(20000.0, gt=0, le=1e7)

    _world_exists = field_validator("world")(existing_file("the world file", "give a fakes.World JSON, or leave world out"))
