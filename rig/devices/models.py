"""Config models every device kind shares: the strict base, an axis, the stage's common
fields, and the simulated world behind the fakes."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class StrictModel(BaseModel):
    """A config section: unknown keys are errors (a misspelt key must not be ignored)."""

    model_config = ConfigDict(extra="forbid")


class AxisConfig(StrictModel):
    """One stage axis: its name and soft limits (mm), checked before any byte is sent."""

    name: str
    minimum_mm: float
    maximum_mm: float
    speed_mm_s: float = Field(50.0, gt=0, description="profile speed (cia402, zaber); grbl reads its own $110-$112")
    acceleration_mm_s2: float = Field(500.0, gt=0, description="profile acceleration (cia402, zaber); grbl reads $120-$122")

    @model_validator(mode="after")
    def _ordered(self) -> AxisConfig:
        if self.minimum_mm >= self.maximum_mm:
            raise ValueError(f"minimum_mm ({self.minimum_mm}) must be below maximum_mm ({self.maximum_mm})")
        return self


def default_axes() -> list[AxisConfig]:
    """X, Y, Z over [-300, 0] mm: GRBL's machine space after homing on the fake rig."""
    return [AxisConfig(name=n, minimum_mm=-300.0, maximum_mm=0.0) for n in "XYZ"]


class StageCommon(StrictModel):
    """What every stage section has besides its driver and axes."""

    settle_s: float = Field(0.05, ge=0, description="wait after every move before a frame is grabbed")
    tolerance_mm: float = Field(0.005, gt=0, description="the read-back must be this close to the target")
    reply_timeout_s: float = Field(2.0, gt=0)

    @model_validator(mode="after")
    def _unique_axis_names(self) -> StageCommon:
        names = [axis.name for axis in getattr(self, "axes", [])]
        if len(set(names)) != len(names):
            raise ValueError(f"axis names must be unique, got {names}")
        return self


class FakeRigConfig(StrictModel):
    """The simulated world behind the fakes (used by the fake drivers and --dry-run)."""

    world: str | None = Field(None, description="a world file (fakes.World JSON); the default world when omitted")
    seed: int = 0
    stage_speed_mm_s: float = Field(2000.0, gt=0)
    stage_acceleration_mm_s2: float = Field(20000.0, gt=0)
