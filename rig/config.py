"""The rig's configuration (``rig.toml``), validated by pydantic.

With no file, ``RigConfig()`` is the built-in fake rig: the GRBL simulator on a
pseudo-terminal carrying the fake camera in front of the default simulated world.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr, ValidationError, model_validator

from rig.errors import RigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from rig.devices import (
    CAMERA_KINDS,
    DEFAULT_CAMERA_DRIVER,
    DEFAULT_STAGE_DRIVER,
    DEFAULT_WAND_CAMERA_DRIVER,
    STAGE_KINDS,
    AxisConfig,
    CameraConfig,
    FakeCameraConfig,
    FakeGrblStageConfig,
    FakeRigConfig,
    StageConfig,
    StrictModel,
)

__all__ = ["AxisConfig", "ConfigError", "FakeRigConfig", "PlanDefaults", "RigConfig", "WandConfig", "load_config"]


class PlanDefaults(StrictModel):
    groups: int = Field(8, ge=5)
    min_move_mm: float = Field(80.0, gt=0)
    max_move_mm: float = Field(200.0, gt=0)
    margin_mm: float = Field(5.0, ge=0)

    @model_validator(mode="after")
    def _lengths(self) -> PlanDefaults:
        if self.min_move_mm > self.max_move_mm:
            raise ValueError("min_move_mm must not exceed max_move_mm")
        return self


class WandConfig(StrictModel):
    """The cameras of ``rig wand acquire`` (without --dry-run), ``[[wand.cameras]]`` with camera 0
    the reference, and the wand's length. A ``[wand.left]`` and ``[wand.right]`` (the first
    format) read as cameras 0 and 1."""

    cameras: list[CameraConfig] = Field(min_length=2)
    bar_length_mm: float = Field(750.6, gt=0)
    max_pair_skew_ms: float = Field(
        2.0,
        gt=0,
        description="cameras with device clocks: a frame whose views were exposed further apart than this is dropped and taken again",
    )

    @model_validator(mode="before")
    @classmethod
    def _from_left_and_right(cls, data: Any) -> Any:
        if isinstance(data, dict) and "cameras" not in data and ("left" in data or "right" in data):
            old = dict(data)
            cameras = [old.pop("left", None), old.pop("right", None)]
            return {**old, "cameras": cameras}
        return data

    @model_validator(mode="after")
    def _real_cameras(self) -> WandConfig:
        for number, camera in enumerate(self.cameras):
            if CAMERA_KINDS[camera.driver].simulated:
                raise ValueError(f"camera {number} is the fake camera; the simulated stereo rig is 'rig wand acquire --dry-run'")
        return self


# What [calibration] lens_model may say: "auto" chooses among the models by the data;
# the others fix the model (mrcal's names: LENSMODEL_OPENCV4, 5, 8; and OpenCV's fisheye). opencv8
# estimates the rational k4 with k5 k6 held at zero (calib.selfcal.refine says why): six.
LENS_MODEL_CHOICES: dict[str, int | tuple[int, ...] | Literal["auto", "fisheye"]] = {
    "auto": "auto",
    "opencv4": 4,
    "opencv5": 5,
    "opencv8": 6,
    "opencv12": (0, 1, 2, 3, 4, 8, 9, 10, 11),  # k1 k2 p1 p2 k3 and the thin prism's s1..s4
    "fisheye": "fisheye",
}


class CalibrationConfig(StrictModel):
    """How ``rig calibrate`` models the camera."""

    lens_model: Literal["auto", "opencv4", "opencv5", "opencv8", "opencv12", "fisheye"] = Field(
        "auto",
        description="auto: the fisheye when a translation's matches say the field passes 120 degrees, else k1 k2 p1 p2,"
        " grown to k3 and then the rational k4, and by the thin prism's s1..s4, while the residuals need them and the"
        " added coefficients are significant; opencv4 (k1 k2 p1 p2), opencv5 (and k3), opencv8 (and the rational k4, k5"
        " k6 held at zero), opencv12 (k1 k2 p1 p2 k3 and the thin prism's s1..s4), fisheye (Kannala-Brandt k1 k2 k3 k4):"
        " that model",
    )


class RigConfig(StrictModel):
    """The whole rig. The stage and camera sections are unions over the device registry's
    kinds, chosen by their ``driver`` key (the fake rig's when the key is left out)."""

    schema_version: Literal[1] = 1
    stage: StageConfig = Field(default_factory=FakeGrblStageConfig)
    camera: CameraConfig = Field(default_factory=FakeCameraConfig)
    plan: PlanDefaults = Field(default_factory=PlanDefaults)
    fake: FakeRigConfig = Field(default_factory=FakeRigConfig)
    wand: WandConfig | None = None
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)
    # The file it was read from (None for the built-in fake rig), for the commands a message
    # tells a user to type: a resume needs the same --config.
    _source_path: Path | None = PrivateAttr(None)

    @property
    def source_path(self) -> Path | None:
        return self._source_path

    @model_validator(mode="after")
    def _trigger_wiring(self) -> RigConfig:
        output = STAGE_KINDS[self.stage.driver].trigger_output(self.stage)
        if output is not None and not CAMERA_KINDS[self.camera.driver].line_triggered(self.camera):
            able = [kind.name for kind in CAMERA_KINDS.values() if kind.waits_on_line is not None]
            raise ValueError(
                f'[stage] trigger_output = "{output}" pulses a camera\'s trigger line: give [camera] driver = "{" or ".join(able)}"'
                ' and trigger = "hardware"'
            )
        return self

    @model_validator(mode="before")
    @classmethod
    def _default_drivers(cls, data: Any) -> Any:
        # A section without 'driver' means the fake device, as it always has.
        if not isinstance(data, dict):
            return data
        data = {
            **data,
            "stage": _with_driver(data.get("stage"), DEFAULT_STAGE_DRIVER),
            "camera": _with_driver(data.get("camera"), DEFAULT_CAMERA_DRIVER),
        }
        if isinstance(data.get("wand"), dict):
            wand = data["wand"]
            # The wand's pair is always real cameras ('rig wand acquire --dry-run' simulates the whole rig).
            cameras = wand.get("cameras")
            data["wand"] = {
                **wand,
                **{side: _with_driver(wand[side], DEFAULT_WAND_CAMERA_DRIVER) for side in ("left", "right") if side in wand},
                **({"cameras": [_with_driver(c, DEFAULT_WAND_CAMERA_DRIVER) for c in cameras]} if isinstance(cameras, list) else {}),
            }
        return {key: value for key, value in data.items() if value is not None}


def _with_driver(section: Any, default: str) -> Any:
    return {"driver": default, **section} if isinstance(section, dict) else section


class ConfigError(RigError):
    """A config file that cannot be used; ``problems`` lists (field path, message)."""

    def __init__(self, path: str, problems: list[tuple[str, str]]) -> None:
        self.path, self.problems = path, problems
        super().__init__(f"{path}: " + "; ".join(f"{where}: {what}" for where, what in problems))


_HINTS = {
    "extra_forbidden": "remove it, or check its spelling against docs/config.md",
    "missing": "add it",
    "literal_error": "use one of the allowed values",
    "union_tag_invalid": "use one of the drivers listed (docs/config.md)",
    "greater_than": "use a larger value",
    "greater_than_equal": "use a larger value",
}


def _resolve_relative_files(data: dict[str, Any], folder: Path) -> None:
    """Files a config names (the world, the drives' EDS) are found from the config's own
    folder when relative, wherever the command is run from."""
    for section, key in (("fake", "world"), ("stage", "eds")):
        table = data.get(section)
        if isinstance(table, dict) and isinstance(table.get(key), str) and not Path(table[key]).is_absolute():
            table[key] = str(folder / table[key])


def load_config(path: str | Path | None) -> RigConfig:
    """The config in ``path`` (TOML), or the built-in fake rig when ``path`` is None."""
    if path is None:
        return RigConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(path), [("file", "not found; check the path")]) from None
    except IsADirectoryError:
        raise ConfigError(str(path), [("file", "is a folder; give the rig.toml in it")]) from None
    except UnicodeDecodeError as error:
        raise ConfigError(str(path), [("file", f"is not UTF-8 text (byte {error.start}); save it as UTF-8")]) from None
    except OSError as error:
        raise ConfigError(str(path), [("file", f"cannot be read ({error.strerror})")]) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(str(path), [("syntax", f"{error}; fix the TOML")]) from None
    _resolve_relative_files(data, path.parent)
    try:
        config = RigConfig.model_validate(data)
    except ValidationError as error:
        problems = []
        for item in error.errors():
            where = ".".join(str(p) for p in item["loc"]) or "(top level)"
            hint = _HINTS.get(item["type"])
            message = item["msg"].removeprefix("Value error, ")
            problems.append((where, f"{message}{f' ({hint})' if hint else ''}"))
        raise ConfigError(str(path), problems) from None
    config._source_path = path
    return config
