"""``rig calibrate``: the image pipeline and the calibration core on a session."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from calib import PARAMETER_NAMES, CapturedFrame, Intrinsics, SelfcalMethod, SequenceCalibration, calibrate_sequence
from calib.camera import coefficient_names
from calib.methods import parse_method
from calib.progress import ProgressCallback, no_progress
from calib.selfcal.budget import GEOMETRY_TERM, REPEATABILITY_TERM, ROTATION_TERM, error_budget
from calib.selfcal.refine import (
    FISHEYE,
    PRISM_INDICES,
    LensChoice,
    RefinedSolution,
)
from calib.selfcal.stage_geometry import StageGeometry
from rig.config import LENS_MODEL_CHOICES, CalibrationConfig
from rig.decoding import DecodedFrames, is_calibration_frame
from rig.devices.models import StageGeometryConfig
from rig.memory import return_freed_memory
from rig.plan import Plan
from rig.records import (
    ErrorBudgetRecord,
    HalfCalibration,
    LensCheck,
    SelfcalResult,
    SessionDirectory,
    SessionError,
    SplitCheck,
    VignettingRecord,
    ZeroSkewModel,
)
from rig.stage_geometry import recorded_geometry, stage_geometry, stage_uncertainty

# The linear estimate is written beside the refined one, never over it.
RESULT_FILES = {SelfcalMethod.REFINED: "calibration.json", SelfcalMethod.LINEAR: "calibration_linear.json"}


class SessionFrame(CapturedFrame):
    """A session's frame whose image is read from its file when asked for (through
    ``DecodedFrames``), so that a calibration holds few frames at a time."""

    _path: Path
    _decoded: DecodedFrames

    def __init__(self, path: Path, decoded: DecodedFrames, stage_position_mm: np.ndarray, group: int, role: str, name: str) -> None:
        # CapturedFrame is frozen: its fields are set as its own __init__ would.
        for attribute, value in (
            ("_path", path),
            ("_decoded", decoded),
            ("stage_position_mm", stage_position_mm),
            ("group", group),
            ("role", role),
            ("name", name),
        ):
            object.__setattr__(self, attribute, value)

    @property
    def image(self) -> np.ndarray:
        return self._decoded.image(self._path)


def load_frames(
    session: SessionDirectory,
    progress: ProgressCallback = no_progress,
    geometry: StageGeometry | None = None,
    decoded: DecodedFrames | None = None,
) -> list[CapturedFrame]:
    """The session's self-calibration frames, at the stage positions ``geometry`` says the
    read-backs really were (the read-backs themselves when it is omitted). Each frame's file is
    checked against its sha256 now and decoded when the calibration reads it (through
    ``decoded``, which may have begun on them)."""
    geometry = geometry or StageGeometry()
    decoded = decoded or DecodedFrames()
    frames: list[CapturedFrame] = []
    records = session.frames()
    for number, record in enumerate(records):
        progress("reading frames", number, len(records))
        if not is_calibration_frame(record.group, record.role):
            continue
        path = session.verify_image(record.image, record.sha256, f"frame {record.index}")
        frames.append(
            SessionFrame(
                path,
                decoded,
                stage_position_mm=geometry.true_displacements(np.asarray(record.readback_mm, float)),
                group=record.group,
                role=record.role,
                name=f"frame {record.index}",
            )
        )
    return frames


def calibrate_session(
    root: str | Path,
    method: SelfcalMethod | str = SelfcalMethod.REFINED,
    progress: ProgressCallback = no_progress,
    split: bool = False,
    geometry: StageGeometryConfig | None = None,
    report: bool = True,
) -> tuple[SelfcalResult, SequenceCalibration]:
    """Calibrate a complete session; write ``calibration.json`` into it, and for the refined
    method the HTML report unless ``report`` is False (``write_report`` then writes it);
    return the result. ``geometry`` is the stage's ``[stage.geometry]`` (the one the session
    recorded, else the default, when omitted)."""
    result, sequence = calibration_numbers(root, method, progress, split, geometry)
    result = complete_calibration(root, result, sequence, progress)
    if report and result.method is SelfcalMethod.REFINED:
        write_report(root, sequence, progress)
    return result, sequence


def calibration_numbers(
    root: str | Path,
    method: SelfcalMethod | str = SelfcalMethod.REFINED,
    progress: ProgressCallback = no_progress,
    split: bool = False,
    geometry: StageGeometryConfig | None = None,
    decoded: DecodedFrames | None = None,
    lens_model: str | None = None,
) -> tuple[SelfcalResult, SequenceCalibration]:
    """What ``rig calibrate`` prints: the calibration of a complete session with its error
    budget (and ``split``'s two halves), before the zero-skew refit and the files
    (``complete_calibration``); ``decoded`` the frames' decoding, if it has begun;
    ``lens_model`` as ``[calibration] lens_model`` says it (the session's own by default)."""
    method = parse_method(SelfcalMethod, method)
    session = SessionDirectory(root)
    data = session.read_complete("selfcal")
    geometry = geometry or recorded_geometry(data.config)
    axis_map = stage_geometry(geometry)
    frames = load_frames(session, progress, axis_map, decoded)
    lens = LENS_MODEL_CHOICES[lens_model or recorded_lens_model(data.config)]
    sequence = calibrate_sequence(frames, with_distortion=lens, progress=progress)
    budget = None
    if method is SelfcalMethod.REFINED:
        progress("error budget", 0, 1)
        budget = budget_record(sequence, geometry)
        progress("error budget", 1, 1)
    result = selfcal_result(sequence, method, plan=data.plan, script=data.script, budget=budget)
    if split:
        progress("calibrating two halves of the groups", 0, 1)
        result = result.model_copy(update={"split": split_check(sequence)})
        progress("calibrating two halves of the groups", 1, 1)
    return result, sequence


def complete_calibration(
    root: str | Path, result: SelfcalResult, sequence: SequenceCalibration, progress: ProgressCallback = no_progress
) -> SelfcalResult:
    """The refined calibration with its zero-skew refit (what exports carry), saved as
    ``calibration.json``; the linear one saved as ``calibration_linear.json``."""
    if result.method is SelfcalMethod.REFINED:
        progress("refitting with skew held at 0", 0, 1)
        result = result.model_copy(update={"zero_skew": zero_skew_record(sequence, sequence.refit_without_skew())})
        progress("refitting with skew held at 0", 1, 1)
    result.save(Path(root) / RESULT_FILES[result.method])
    return result


def write_report(root: str | Path, sequence: SequenceCalibration, progress: ProgressCallback = no_progress) -> Path:
    """The HTML report of a session refined into ``sequence`` (its residuals saved beside it);
    returns the page."""
    progress("writing the report", 0, 1)
    # Imported here: matplotlib is 29 MiB resident, which the calibration need not carry.
    from rig.report import build_report, save_residuals

    return_freed_memory()  # the report starts from what the calibration left, not its peak
    save_residuals(Path(root), sequence.observation_names(), sequence.refined.observed_px, sequence.refined.residual_px)
    page = build_report(root)
    progress("writing the report", 1, 1)
    return page


def budget_record(sequence: SequenceCalibration, geometry: StageGeometryConfig) -> ErrorBudgetRecord:
    """The refined estimate's error budget under the stage's stated geometry uncertainty."""
    axis_map = stage_geometry(geometry).axis_map()
    reported = [np.linalg.solve(axis_map, np.asarray(g.moves_mm, float).T).T for g in sequence.observations]
    budget = error_budget(sequence.observations, sequence.refined, sequence.with_distortion, stage_uncertainty(geometry), reported)

    def named(values: np.ndarray) -> dict[str, float]:
        return dict(zip(budget.names, (float(v) for v in values), strict=True))

    return ErrorBudgetRecord(
        stage_geometry=geometry,
        statistical=named(budget.statistical),
        terms={term: named(values) for term, values in budget.terms.items()},
        systematic=named(budget.systematic),
        total=named(budget.total),
        total_covariance=budget.total_covariance.tolist(),
    )


def budget_note(budget: ErrorBudgetRecord) -> str:
    """Which part of the 1-sigma dominates, in words, with what to do about it."""
    name = max(PARAMETER_NAMES, key=lambda n: budget.total[n])
    term, value = max(((t, values[name]) for t, values in budget.terms.items()), key=lambda item: item[1])
    statistical = budget.statistical[name]
    if value <= statistical:
        return f"the 1-sigma is mostly statistical ({name}: {statistical:.4f} of {budget.total[name]:.4f} px): more groups would narrow it"
    geometry_advice = (
        # Once a measured geometry is in use, measuring it is not the advice again.
        "the stated [stage.geometry] 1-sigma is what it is; a finer measurement (rig stage check-geometry over a"
        " longer --travel-mm, or a larger board) would narrow it"
        if stated_geometry_measured(budget.stage_geometry)
        else "measure the stage's squareness and scale (rig stage check-geometry) and put them in [stage.geometry]"
    )
    advice = {
        GEOMETRY_TERM: geometry_advice,
        REPEATABILITY_TERM: "approach every position from one side, or use a stage that repeats better",
        ROTATION_TERM: "stiffen the mount, or measure the stage's error motion and state it in [stage.geometry]",
    }[term]
    return f"the {term} dominates the 1-sigma ({name}: {value:.4f} of {budget.total[name]:.4f} px): {advice}"


def stated_geometry_measured(geometry: StageGeometryConfig) -> bool:
    """Whether a [stage.geometry] states a measured axis map (not the defaults' unknown one)."""
    default = StageGeometryConfig()
    measured = ("squareness_deg", "scale_error_percent", "matrix", "squareness_sigma_deg", "scale_sigma_percent")
    return any(getattr(geometry, name, None) != getattr(default, name, None) for name in measured)


def selfcal_result(
    sequence: SequenceCalibration,
    method: SelfcalMethod,
    plan: Plan | None = None,
    script: dict[str, Any] | None = None,
    zero_skew: RefinedSolution | None = None,
    budget: ErrorBudgetRecord | None = None,
) -> SelfcalResult:
    """The calibration record of a sequence: the chosen estimate, and the refinement's
    uncertainty, distortion and residuals where the method is ``refined``."""
    refined, linear = sequence.refined, sequence.linear
    is_refined = method is SelfcalMethod.REFINED
    chosen = refined if is_refined else linear
    return SelfcalResult.model_validate(
        {
            "method": method,
            "image_size": sequence.image_size,
            **_estimate(chosen),
            # the five and, when estimated, k1 k2 p1 p2
            "std_statistical": dict(refined.std) if is_refined else None,
            "std_total": (dict(budget.total) if budget is not None else dict(refined.std)) if is_refined else None,
            "parameter_names": list(refined.std),  # the covariance's order
            "covariance": np.asarray(refined.covariance).tolist() if is_refined else None,
            "distortion": _distortion(refined) if is_refined else None,
            "lens_model": refined.lens_model if is_refined else "opencv",
            "rms_reprojection_px": refined.rms_px if is_refined else None,
            "frame_rms_px": {f.name: f.residual_rms_px for f in sequence.frames if f.used and np.isfinite(f.residual_rms_px)}
            if is_refined
            else {},
            "frames_used": sequence.frames_used,
            "frames_rejected": sequence.frames_rejected,
            "rejected": {f.name: f.reason for f in sequence.frames if not f.used},
            "messages": sequence.messages,
            "linear": {**_estimate(linear), "condition_number": linear.condition_number},
            "zero_skew": None if zero_skew is None else zero_skew_record(sequence, zero_skew),
            "budget": budget,
            "lens_check": lens_check_record(sequence) if is_refined else None,
            "vignetting": vignetting_record(sequence) if is_refined else None,
            "stage_to_camera": refined.stage_to_camera.tolist(),
            "plan": plan,
            "script": script,
        }
    )


def lens_check_record(sequence: SequenceCalibration) -> LensCheck | None:
    check = sequence.lens_adequacy
    if check is None:
        return None
    return LensCheck(
        radius_px=check.radius_px.tolist(),
        radial_mean_px=check.radial_mean_px.tolist(),
        radial_error_px=check.radial_error_px.tolist(),
        chi2=check.chi2,
        dof=check.dof,
        p_value=check.p_value,
        azimuth_deg=check.azimuth_deg.tolist(),
        azimuth_mean_px=[(float(a), float(b)) for a, b in check.azimuth_mean_px],
        azimuth_error_px=[(float(a), float(b)) for a, b in check.azimuth_error_px],
        azimuth_chi2=check.azimuth_chi2,
        azimuth_dof=check.azimuth_dof,
        azimuth_p_value=check.azimuth_p_value,
        adequate=check.adequate,
        lens_model=lens_model_name(sequence.with_distortion),
        chosen_because=sequence.lens_choice,
    )


def lens_model_name(with_distortion: LensChoice) -> str:
    """The name calibration.json gives the lens model a refinement estimated."""
    if not with_distortion:
        return "pinhole"
    if with_distortion == FISHEYE:
        return FISHEYE
    if isinstance(with_distortion, tuple):
        return "opencv12" if set(PRISM_INDICES) <= set(with_distortion) else f"opencv{max(with_distortion) + 1}"
    names = {terms: name for name, terms in LENS_MODEL_CHOICES.items() if isinstance(terms, int)}
    return names.get(int(with_distortion), f"opencv{int(with_distortion)}")


def vignetting_record(sequence: SequenceCalibration) -> VignettingRecord | None:
    field = sequence.sensor_field
    if field is None:
        return None
    return VignettingRecord(darkest_share=field.darkest_share, divided_out=field.applied, tracks_used=field.tracks_used)


def recorded_lens_model(config_snapshot: dict[str, Any] | None) -> str:
    """``[calibration] lens_model`` of a session's config snapshot; "auto" when it has none."""
    section = (config_snapshot or {}).get("calibration") or {}
    try:
        return CalibrationConfig.model_validate(section).lens_model
    except ValidationError as error:
        raise SessionError(
            f"the session's calibration.lens_model is invalid ({error.errors()[0]['msg']}); give it with --config rig.toml"
        ) from None


def zero_skew_record(sequence: SequenceCalibration, zero_skew: RefinedSolution) -> ZeroSkewModel:
    return ZeroSkewModel.model_validate(
        {
            **_estimate(zero_skew),
            "std": zero_skew.std,
            "covariance": np.asarray(zero_skew.covariance).tolist(),
            "distortion": _distortion(zero_skew) if sequence.with_distortion else None,
            "lens_model": zero_skew.lens_model,
            "rms_reprojection_px": zero_skew.rms_px,
            "rms_increase_px": zero_skew.rms_px - sequence.refined.rms_px,
        }
    )


def split_check(sequence: SequenceCalibration) -> SplitCheck:
    """Calibrate the even and the odd groups apart and compare them where it matters: in the image."""
    from calib.compare import compare  # only for --split: nothing the plain calibration needs
    from calib.selfcal.split import calibrate_halves

    split = calibrate_halves(sequence)
    halves = [s.camera_model(sequence.image_size) for s in (split.a, split.b)]
    comparison = compare(halves[0], halves[1])
    return SplitCheck(
        a=HalfCalibration.model_validate({**_estimate(split.a), "groups": split.groups_a, "std": split.a.std}),
        b=HalfCalibration.model_validate({**_estimate(split.b), "groups": split.groups_b, "std": split.b.std}),
        median_difference_px=comparison.median_px,
        max_difference_px=comparison.max_px,
        max_sigmas=comparison.max_sigmas,
        consistent=comparison.consistent,
        verdict=f"the two halves ({len(split.groups_a)} and {len(split.groups_b)} groups): {comparison.verdict()}",
    )


def _distortion(solution: RefinedSolution) -> dict[str, float]:
    return dict(zip(coefficient_names(solution.lens_model), map(float, solution.distortion), strict=False))


def _estimate(solution: Intrinsics) -> dict[str, Any]:
    """K and the five named intrinsics of an estimate, as the result records them."""
    return {"K": solution.K.tolist(), **solution.as_dict()}
