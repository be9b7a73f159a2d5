"""The rig's configuration (``rig.toml``), validated by pydantic.

With no file, ``RigConfig()`` is the built-in fake rig: the GRBL simulator on a
pseudo-terminal carrying the fake camera in front of the default simulated world.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AxisConfig(_Model):
    """One stage axis: soft limits (mm), and for CiA 402 / Zaber the device address and
    units (counts or microsteps per mm), speed and acceleration."""

    name: str
    minimum_mm: float
    maximum_mm: float
    node_id: int | None = Field(None, ge=1, le=127, description="CiA 402 node id")
    device: int | None = Field(None, ge=1, le=99, description="Zaber device address")
    axis: int = Field(1, ge=1, description="Zaber axis number")
    units_per_mm: float | None = Field(None, gt=0, description="CiA 402 counts or Zaber microsteps per mm")
    speed_mm_s: float = Field(50.0, gt=0)
    acceleration_mm_s2: float = Field(500.0, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> AxisConfig:
        if self.minimum_mm >= self.maximum_mm:
            raise ValueError(f"minimum_mm ({self.minimum_mm}) must be below maximum_mm ({self.maximum_mm})")
        return self


def _default_axes() -> list[AxisConfig]:
    return [AxisConfig(name=n, minimum_mm=-300.0, maximum_mm=0.0) for n in "XYZ"]


class StageConfig(_Model):
    driver: Literal["fake-grbl", "grbl", "cia402", "zaber"] = "fake-grbl"
    port: str | None = Field(None, description="serial port or serial_for_url URL (grbl, zaber)")
    can_interface: str = "socketcan"
    can_channel: str | None = Field(None, description="CAN channel (cia402), e.g. can0")
    eds: str | None = Field(None, description="the drives' EDS file (cia402); the generic one when omitted")
    axes: list[AxisConfig] = Field(default_factory=_default_axes, min_length=1, max_length=3)
    feed_mm_min: float | None = Field(None, gt=0, description="GRBL feed rate; the slowest axis's max rate when omitted")
    settle_s: float = Field(0.05, ge=0)
    tolerance_mm: float = Field(0.005, gt=0)
    reply_timeout_s: float = Field(2.0, gt=0)

    @model_validator(mode="after")
    def _connection(self) -> StageConfig:
        if self.driver in ("grbl", "zaber") and not self.port:
            raise ValueError(f"the {self.driver} driver needs 'port' (for example /dev/ttyUSB0)")
        if self.driver == "cia402":
            if not self.can_channel:
                raise ValueError("the cia402 driver needs 'can_channel' (for example can0)")
            missing = [a.name for a in self.axes if a.node_id is None or a.units_per_mm is None]
            if missing:
                raise ValueError(f"cia402 axes need node_id and units_per_mm: missing on {', '.join(missing)}")
        if self.driver == "zaber":
            missing = [a.name for a in self.axes if a.device is None or a.units_per_mm is None]
            if missing:
                raise ValueError(f"zaber axes need device and units_per_mm: missing on {', '.join(missing)}")
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise ValueError(f"axis names must be unique, got {names}")
        return self


class CameraConfig(_Model):
    driver: Literal["fake", "opencv"] = "fake"
    source: int | str | None = Field(None, description="OpenCV device index, path or image sequence")
    width_px: int | None = Field(None, gt=0)
    height_px: int | None = Field(None, gt=0)
    exposure: float | None = None

    @model_validator(mode="after")
    def _source(self) -> CameraConfig:
        if self.driver == "opencv" and self.source is None:
            raise ValueError("the opencv camera needs 'source' (a device index such as 0, or a path)")
        return self


class PlanDefaults(_Model):
    groups: int = Field(8, ge=5)
    min_move_mm: float = Field(80.0, gt=0)
    max_move_mm: float = Field(200.0, gt=0)
    margin_mm: float = Field(5.0, ge=0)

    @model_validator(mode="after")
    def _lengths(self) -> PlanDefaults:
        if self.min_move_mm > self.max_move_mm:
            raise ValueError("min_move_mm must not exceed max_move_mm")
        return self


class FakeRigConfig(_Model):
    """The simulated world behind the fakes (used by the fake drivers and --dry-run)."""

    world: str | None = Field(None, description="a world file (fakes.World JSON); the default world when omitted")
    seed: int = 0
    stage_speed_mm_s: float = Field(2000.0, gt=0)
    stage_acceleration_mm_s2: float = Field(20000.0, gt=0)


class WandConfig(_Model):
    """A camera pair for ``rig wand acquire`` (without --dry-run) and the wand's length."""

    left: CameraConfig
    right: CameraConfig
    bar_length_mm: float = Field(750.6, gt=0)


class RigConfig(_Model):
    schema_version: Literal[1] = 1
    stage: StageConfig = Field(default_factory=StageConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    plan: PlanDefaults = Field(default_factory=PlanDefaults)
    fake: FakeRigConfig = Field(default_factory=FakeRigConfig)
    wand: WandConfig | None = None

    def digest(self) -> str:
        """sha256 of the canonical JSON: a session records it to detect a changed config."""
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()


class ConfigError(Exception):
    """A config file that cannot be used; ``problems`` lists (field path, message)."""

    def __init__(self, path: str, problems: list[tuple[str, str]]) -> None:
        self.path, self.problems = path, problems
        super().__init__(f"{path}: " + "; ".join(f"{where}: {what}" for where, what in problems))


_HINTS = {
    "extra_forbidden": "remove it, or check its spelling against docs/config.md",
    "missing": "add it",
    "literal_error": "use one of the allowed values",
    "greater_than": "use a larger value",
    "greater_than_equal": "use a larger value",
}


def load_config(path: str | Path | None) -> RigConfig:
    """The config in ``path`` (TOML), or the built-in fake rig when ``path`` is None."""
    if path is None:
        return RigConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), [("file", "not found; check the path")]) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(str(path), [("syntax", f"{error}; fix the TOML")]) from None
    try:
        return RigConfig.model_validate(data)
    except ValidationError as error:
        problems = []
        for item in error.errors():
            where = ".".join(str(p) for p in item["loc"]) or "(top level)"
            hint = _HINTS.get(item["type"])
            message = item["msg"].removeprefix("Value error, ")
            problems.append((where, f"{message}{f' ({hint})' if hint else ''}"))
        raise ConfigError(str(path), problems) from None
