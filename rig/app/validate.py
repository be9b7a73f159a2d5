"""``rig validate``: a session's scene rebuilt with a calibration and the stage's moves, its
planes measured against a simulated world's truth or what the user knows (paper 000, 5.3.2)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rig.app.errors import Failure

if TYPE_CHECKING:
    from calib.progress import ProgressCallback
    from calib.selfcal.validation import Quantity, Reconstruction
    from fakes.world import World
    from rig.records import MeasuredValue, PlaneAngle, RebuiltPlane, SelfcalResult, SessionRecord, ValidationCheck, ValidationResult

RESULT_FILE = "validation.json"
_KNOWN = re.compile(r"^(?P<name>angle(?P<pair>\d\d)?|distance(?P<plane>\d))=(?P<value>[-+0-9.eE]+)$")
KNOWN_HELP = "NAME=VALUE: angle=DEG (planes 1 and 2), angleIJ=DEG (planes I and J), distanceN=MM (plane N from the camera at stage zero)"
# A world plane is the one a rebuilt plane measures when their normals are this close.
SAME_PLANE_DEG = 5.0


@dataclass(frozen=True)
class Known:
    name: str  # angle12, distance1, ...
    value: float


def parse_known(values: list[str]) -> list[Known]:
    """``--known`` values; Failure naming the one that is not NAME=VALUE."""
    known = []
    for text in values:
        match = _KNOWN.match(text.replace(" ", ""))
        if match is None:
            raise Failure(f"--known {text!r} is not {KNOWN_HELP}; for example --known angle=90")
        try:
            value = float(match["value"])
        except ValueError:
            raise Failure(f"--known {text!r}: {match['value']!r} is not a number") from None
        name = match["name"]
        if name == "angle":
            name = "angle12"
        if name.startswith("angle") and (name[5] == name[6] or "0" in name[5:]):
            raise Failure(f"--known {text!r}: an angle is between two different planes numbered from 1, e.g. angle12")
        if name.startswith("distance") and name[-1] == "0":
            raise Failure(f"--known {text!r}: planes are numbered from 1, e.g. distance1")
        known.append(Known(name, value))
    return known


def calibration_for(session: Path, calibration: Path | None) -> tuple[Path, SelfcalResult]:
    """The calibration to rebuild with: ``calibration`` (a calibrated session or its
    calibration.json), else the session's own."""
    from rig.records import SelfcalResult

    source = calibration if calibration is not None else session
    path = source / "calibration.json" if source.is_dir() else source
    if not path.exists():
        if calibration is None:
            raise Failure(
                f"{session} has no calibration.json; run 'rig calibrate {session}', or rebuild with another session's"
                " calibration: --calibration CALIBRATED_SESSION"
            )
        raise Failure(f"{path} does not exist; give a calibrated session or its calibration.json to --calibration")
    result = SelfcalResult.load(path)
    if result.method.value != "refined" or result.budget is None:
        raise Failure(f"{path} is a {result.method.value} calibration; validate with the refined one (rig calibrate without --method)")
    return path, result


def validate_session(
    session: Path, calibration: Path | None, known: list[Known], progress: ProgressCallback, threads: int = 2
) -> ValidationResult:
    """Rebuild and measure ``session``'s scene; the result is saved as its validation.json."""
    from calib.camera import CameraModel
    from calib.selfcal.validation import validate
    from rig.calibration import load_frames
    from rig.records import SessionDirectory, ValidationResult
    from rig.stage_geometry import stage_geometry, stage_uncertainty

    directory = SessionDirectory(session)
    data = directory.read_complete("selfcal")
    source, result = calibration_for(session, calibration)
    assert result.budget is not None  # calibration_for refuses a calibration without one
    frames = load_frames(directory, progress)
    if frames:
        height, width = frames[0].image.shape[:2]
        if (width, height) != tuple(result.image_size):
            raise Failure(
                f"{session}'s frames are {width}x{height}, the calibration in {source} is of a {result.image_size[0]}x{result.image_size[1]} camera"
            )
    recorded = result.camera_model()
    camera = CameraModel(
        recorded.K,
        recorded.distortion,
        recorded.image_size,
        np.asarray(result.budget.total_covariance, float),
        tuple(result.parameter_names),
        lens_model=recorded.lens_model,
    )
    geometry = result.budget.stage_geometry
    progress("rebuilding the scene", 0, 1)
    rebuilt = validate(
        frames,
        camera,
        np.asarray(result.stage_to_camera, float),
        stage_geometry(geometry),
        stage_uncertainty(geometry).geometry_sigma(),
        threads=threads,
    )
    progress("rebuilding the scene", 1, 1)
    checks = _world_checks(rebuilt, data) + [_known_check(rebuilt, k) for k in known]
    record = ValidationResult(
        calibration=str(source),
        point_pairs=rebuilt.pairs,
        planes=_planes(rebuilt),
        angles=_angles(rebuilt),
        checks=checks,
        messages=rebuilt.messages + _unmatched(data, rebuilt, known),
    )
    record.save(session / RESULT_FILE)
    return record


def _value(quantity: Quantity) -> MeasuredValue:
    from rig.records import MeasuredValue

    return MeasuredValue(
        value=quantity.value,
        std_statistical=quantity.std_statistical,
        std_calibration=quantity.std_calibration,
        std_total=quantity.std_total,
    )


def _planes(rebuilt: Reconstruction) -> list[RebuiltPlane]:
    from rig.records import RebuiltPlane

    return [
        RebuiltPlane(
            number=i + 1,
            normal=(float(p.normal[0]), float(p.normal[1]), float(p.normal[2])),
            distance_mm=_value(p.distance_mm),
            points=p.points,
            groups=p.groups,
            rms_mm=p.rms_mm,
        )
        for i, p in enumerate(rebuilt.planes)
    ]


def _angles(rebuilt: Reconstruction) -> list[PlaneAngle]:
    from rig.records import PlaneAngle

    return [PlaneAngle(planes=(j + 1, i + 1), angle_deg=_value(q)) for (j, i), q in sorted(rebuilt.angles_deg.items())]


def _measured(rebuilt: Reconstruction, name: str) -> Quantity | None:
    if name.startswith("angle"):
        a, b = sorted((int(name[5]) - 1, int(name[6]) - 1))
        return rebuilt.angles_deg.get((a, b))
    index = int(name[8:]) - 1
    return rebuilt.planes[index].distance_mm if index < len(rebuilt.planes) else None


def _check(name: str, measured: Quantity, expected: float, source: str) -> ValidationCheck:
    from rig.records import VALIDATION_SIGMAS, ValidationCheck

    sigmas = abs(measured.value - expected) / measured.std_total if measured.std_total > 0 else float("inf")
    return ValidationCheck(
        name=name,
        measured=measured.value,
        expected=expected,
        source=source,  # type: ignore[arg-type]
        std_total=measured.std_total,
        sigmas=sigmas,
        consistent=bool(sigmas <= VALIDATION_SIGMAS),
    )


def _known_check(rebuilt: Reconstruction, known: Known) -> ValidationCheck:
    measured = _measured(rebuilt, known.name)
    if measured is None:
        raise Failure(
            f"--known {known.name}={known.value:g}: the scene has {len(rebuilt.planes)} planes; number planes as rig validate prints them"
        )
    return _check(known.name, measured, known.value, "known")


def simulated_world(data: SessionRecord) -> World | None:
    """The world a dry-run session saw, when its config names one that is still there."""
    from pydantic import ValidationError

    from fakes.world import WorldFileError
    from rig.config import RigConfig
    from rig.hardware import simulated_world as world_of

    if not data.dry_run or data.config is None:
        return None
    try:
        return world_of(RigConfig.model_validate(data.config))
    except (ValidationError, WorldFileError, OSError):
        return None


def _world_checks(rebuilt: Reconstruction, data: SessionRecord) -> list[ValidationCheck]:
    """The rebuilt planes against the simulated world's own, matched by their normals."""
    world = simulated_world(data)
    if world is None:
        return []
    centre = np.asarray(world.mount.offset_mm, float)  # the camera centre with the stage at zero
    truth: dict[int, tuple[np.ndarray, float]] = {}
    for index, plane in enumerate(rebuilt.planes):
        for world_plane in world.planes:
            normal = world_plane.axes[2]
            offset_from_camera = float(normal @ (centre - np.asarray(world_plane.center_mm, float)))
            if offset_from_camera < 0:
                normal, offset_from_camera = -normal, -offset_from_camera
            if np.degrees(np.arccos(np.clip(normal @ plane.normal, -1.0, 1.0))) < SAME_PLANE_DEG:
                truth[index] = (normal, offset_from_camera)
    checks = [_check(f"distance{i + 1}", rebuilt.planes[i].distance_mm, d, "world") for i, (_, d) in sorted(truth.items())]
    for (j, i), angle in sorted(rebuilt.angles_deg.items()):
        if i in truth and j in truth:
            expected = float(np.degrees(np.arccos(np.clip(truth[j][0] @ truth[i][0], -1.0, 1.0))))
            checks.append(_check(f"angle{j + 1}{i + 1}", angle, expected, "world"))
    return checks


def _unmatched(data: SessionRecord, rebuilt: Reconstruction, known: list[Known]) -> list[str]:
    if known or data.dry_run:
        return []
    return ["nothing to check the planes against: give what you know of the scene, e.g. --known angle=90 or --known distance1=1500"]
