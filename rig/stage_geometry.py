"""The stage geometry a calibration uses: ``[stage.geometry]`` of the config the session ran
with (its snapshot in session.json), or of a config given to ``rig calibrate --config``
(a stage measured after the session was acquired), or the ideal stage with the default
stated uncertainty for sessions that recorded none."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import ValidationError

from calib.selfcal.budget import StageUncertainty
from calib.selfcal.stage_geometry import StageGeometry
from rig.devices.models import StageGeometryConfig
from rig.records import SessionError


def stage_geometry(config: StageGeometryConfig) -> StageGeometry:
    if config.matrix is not None:
        return StageGeometry(matrix=np.asarray(config.matrix, float))
    squareness = np.radians(config.squareness_deg)
    scale = np.asarray(config.scale_error_percent, float) / 100.0
    return StageGeometry(squareness_rad=(squareness[0], squareness[1], squareness[2]), scale_error=(scale[0], scale[1], scale[2]))


def stage_uncertainty(config: StageGeometryConfig) -> StageUncertainty:
    squareness = np.radians(config.squareness_sigma_deg)
    scale = np.asarray(config.scale_sigma_percent, float) / 100.0
    return StageUncertainty(
        squareness_rad=(squareness[0], squareness[1], squareness[2]),
        scale_error=(scale[0], scale[1], scale[2]),
        repeatability_mm=config.repeatability_mm,
        rotation_rad=float(np.radians(config.rotation_sigma_deg)),
    )


def recorded_geometry(config_snapshot: dict[str, Any] | None) -> StageGeometryConfig:
    """``[stage.geometry]`` of a session's config snapshot; the default when it has none."""
    section = ((config_snapshot or {}).get("stage") or {}).get("geometry")
    if section is None:
        return StageGeometryConfig()
    try:
        return StageGeometryConfig.model_validate(section)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise SessionError(
            f"the session's stage.geometry is invalid ({where}: {first['msg']}); give the stage's geometry with --config rig.toml"
        ) from None
