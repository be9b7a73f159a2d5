"""``rig compare``: two calibrations of one camera, and the map of where they differ."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calib.camera import CameraModel
from calib.compare import Comparison, compare
from rig.export import load_camera_model
from rig.records import SelfcalResult


def compare_files(first: Path, second: Path, figure: Path | None) -> tuple[Comparison, dict[str, Any]]:
    """The comparison and its summary (what ``--json`` prints, ``verdict`` the line the CLI
    prints); the projection-difference map drawn to ``figure`` when given."""
    (model_a, read_a), (model_b, read_b) = load_camera_model(first), load_camera_model(second)
    comparison = compare(model_a, model_b)
    if figure is not None:
        from rig.report.figures import projection_difference
        from rig.storage import write_bytes_atomic

        write_bytes_atomic(figure, projection_difference(comparison, f"{first.name} against {second.name}"))
    summary = {
        "a": read_a,
        "b": read_b,
        "median_difference_px": comparison.median_px,
        "max_difference_px": comparison.max_px,
        "max_sigmas": comparison.max_sigmas,
        "consistent": comparison.consistent,
        "verdict": comparison.verdict(),
        "zero_skew_refit": None,
    }
    for refit, of, original in (("b", "a", first), ("a", "b", second)):
        if is_zero_skew_refit_of(model_b if refit == "b" else model_a, original):
            # Not two calibrations: one is the other's refit with skew held at 0, what every
            # export carries; their difference is what that constraint costs, not a drift,
            # and the two are not independent, so no sigma judges it.
            summary.update(
                zero_skew_refit=refit,
                consistent=True,
                verdict=f"{refit.upper()} is {of.upper()}'s zero-skew refit (the model every export carries), not another"
                f" calibration: they project {comparison.median_px:.4f} px apart (median) and at most {comparison.max_px:.4f} px,"
                " what holding the skew at 0 costs",
            )
    return comparison, summary


def is_zero_skew_refit_of(model: CameraModel, path: Path) -> bool:
    """Whether ``model`` is the zero-skew refit that the calibration at ``path`` (a session or
    a calibration JSON) holds, to the precision an export keeps."""
    source = path / "calibration.json" if path.is_dir() else path
    if source.suffix != ".json" or not source.exists():
        return False
    refit = SelfcalResult.load(source).zero_skew
    if refit is None:
        return False
    same_K = np.allclose(model.K, np.asarray(refit.K, float), rtol=1e-9, atol=1e-9)
    return bool(same_K and np.allclose(model.lens_coefficients, refit.lens_coefficients, rtol=1e-9, atol=1e-12))
