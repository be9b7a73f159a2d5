"""Exports of a calibrated camera (or a wand's pair) in the formats other tools read, and
the readers that read every one of them back (``formats``, ``pair``).

OpenCV's own functions (``projectPoints``, ``undistort``, ``initUndistortRectifyMap``) and
every downstream format here ignore K[0, 1]; a calibration with skew would be read as a
different camera. So every export writes the refit with skew held at 0
(``SelfcalResult.zero_skew``: the bundle adjustment rerun with that constraint, not the skew
dropped) and says what that cost in reprojection RMS. Only the OpenCV export can keep the
skew (``keep_skew``), for code that applies K[0, 1] itself; ``json`` is the whole record.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from calib.camera import CameraModel
from rig.export.formats import FORMATS, ExportError, ExportFormat, detect_format, require_carried
from rig.export.pair import PAIR_FORMATS, check_pair_format, export_pair, read_pair
from rig.records import SelfcalResult

__all__ = [
    "PAIR_FORMATS",
    "ExportError",
    "ExportFormat",
    "check_export_request",
    "check_pair_format",
    "export",
    "export_pair",
    "exported_model",
    "load_camera_model",
    "read_pair",
    "write_camera",
]


def exported_model(result: SelfcalResult, keep_skew: bool = False) -> tuple[CameraModel, str]:
    """The camera an export writes, the zero-skew refit (or the free model with ``keep_skew``),
    and a line saying which it is."""
    if result.zero_skew is None:
        raise ExportError("exports are made from the refined calibration; run 'rig calibrate SESSION' without --method linear")
    if keep_skew:
        return (
            CameraModel(result.camera_matrix, result.distortion_coefficients, result.image_size, lens_model=result.lens_model),
            f"skew kept (K[0,1] = {result.skew:.4f} px): only code that applies K[0,1] projects with this model as calibrated",
        )
    refit = result.zero_skew
    return (
        CameraModel(np.asarray(refit.K, float), refit.lens_coefficients, result.image_size, lens_model=refit.lens_model),
        f"skew {result.skew:.4f} px held at 0 and the model refitted for consumers that ignore K[0,1]:"
        f" reprojection RMS {refit.rms_reprojection_px:.4f} px ({refit.rms_increase_px:+.4f} px)",
    )


def export(
    result: SelfcalResult, fmt: ExportFormat | str, path: str | os.PathLike[str], keep_skew: bool = False, camera_name: str = "camera"
) -> str:
    """Write ``result`` as ``fmt`` to ``path`` atomically; returns the line describing the model."""
    fmt = check_export_request(fmt, keep_skew)
    if fmt is ExportFormat.JSON:
        result.save(path)
        return "the whole calibration record, with the free model, its covariance and the zero-skew refit"
    model, note = exported_model(result, keep_skew)
    write_camera(model, fmt, path, camera_name)
    return note


def write_camera(model: CameraModel, fmt: ExportFormat | str, path: str | os.PathLike[str], camera_name: str = "camera") -> None:
    """One camera in a format other tools read (not json: that is a calibration's whole
    record); ExportError for a lens the format cannot carry, naming the formats that can."""
    chosen = check_export_request(fmt, keep_skew=False)
    if chosen is ExportFormat.JSON:
        raise ExportError("json is a calibration's whole record; write a camera as opencv, ros, kalibr, colmap or mrcal")
    require_carried(model, chosen)
    write, _ = FORMATS[chosen]
    write(model, path, camera_name)


def check_export_request(fmt: ExportFormat | str, keep_skew: bool) -> ExportFormat:
    """The format, or ExportError for one that does not exist or cannot keep the skew (checked
    before a calibration runs, so a typo costs nothing)."""
    try:
        chosen = ExportFormat(fmt)
    except ValueError:
        raise ExportError(f"--export must be one of {', '.join(f.value for f in ExportFormat)}, got {fmt!r}") from None
    if keep_skew and chosen is not ExportFormat.OPENCV:
        raise ExportError(f"{chosen.value} consumers ignore skew, so --keep-skew is only for --export opencv")
    return chosen


READ_AS = {
    ExportFormat.OPENCV: "OpenCV YAML",
    ExportFormat.ROS: "ROS camera_info",
    ExportFormat.KALIBR: "Kalibr camchain",
    ExportFormat.COLMAP: "COLMAP cameras.txt",
    ExportFormat.MRCAL: "mrcal .cameramodel",
}


def _session_kind(folder: Path) -> str | None:
    """What a session folder's session.json says it is (None for a folder that is not one)."""
    import json

    try:
        return str(json.loads((folder / "session.json").read_text()).get("kind", "selfcal"))
    except (OSError, ValueError, AttributeError):
        return None


def load_camera_model(path: str | os.PathLike[str]) -> tuple[CameraModel, str]:
    """A calibrated camera from a session directory, a calibration JSON, or any export of
    one (these carry no covariance); with a line saying what was read."""
    source = Path(path)
    if source.is_dir():
        if _session_kind(source) == "wand":
            raise ExportError(
                f"{path} is a wand session, a calibration of several cameras together: this takes one camera's"
                " (a self-calibration session, its calibration.json or an export of it)"
            )
        source = source / "calibration.json"
        if not source.exists():
            raise ExportError(f"{path} has no calibration.json; run 'rig calibrate {path}' first")
    if not source.exists():
        raise ExportError(f"{source} does not exist; give a session directory, a calibration JSON or an export of one")
    fmt = detect_format(source)
    if fmt is ExportFormat.JSON:
        result = SelfcalResult.load(source)
        return result.camera_model(), f"{source} ({result.method.value}, with its covariance)"
    _, read = FORMATS[fmt]
    try:
        model = read(source)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
        raise ExportError(f"{source} is not a complete {READ_AS[fmt]} ({type(error).__name__}: {error})") from None
    return model, f"{source} ({READ_AS[fmt]}, no covariance)"
