"""``rig compare``: two calibrations of one camera, and the map of where they differ."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from calib.compare import Comparison, compare
from rig.export import load_camera_model


def compare_files(first: Path, second: Path, figure: Path | None) -> tuple[Comparison, dict[str, Any]]:
    """The comparison and its summary (what ``--json`` prints); the projection-difference map
    drawn to ``figure`` when given."""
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
    }
    return comparison, summary
