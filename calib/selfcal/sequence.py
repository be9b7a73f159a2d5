"""Calibration from a captured sequence: frames with the stage positions they were taken at.

Each group is one base frame and two or three moved frames whose stage moves from the base
are mutually orthogonal. Frames that are black, saturated, featureless, blurred, poorly
matched or not related to the base by a pure translation are rejected by name with the
reason; a group left with fewer than two moves is dropped; the calibration proceeds when
enough groups remain and says what it left out.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from calib.camera import PARAMETER_NAMES, coefficient_names
from calib.errors import CalibrationError, DegenerateMotionError, SequenceError
from calib.geometry.homography import fit_homography, transfer
from calib.geometry.normalization import normalizing_transform
from calib.progress import ProgressCallback, no_progress
from calib.selfcal import tracking
from calib.selfcal.adequacy import SIGNIFICANCE as ADEQUACY_SIGNIFICANCE
from calib.selfcal.adequacy import LensAdequacy, lens_adequacy
from calib.selfcal.flat_field import SensorField, TrackedGroup, measure_sensor_field
from calib.selfcal.linear import LinearSolution, linear_intrinsics, sigma_from_minors
from calib.selfcal.motion_map import MotionModel
from calib.selfcal.pipeline import TranslationCalibration
from calib.selfcal.prediction import MovePredictor, ReferenceGroup
from calib.selfcal.refine import (
    FISHEYE,
    PRISM_INDICES,
    LensChoice,
    Observations,
    RefinedSolution,
    distortion_names,
    distortion_terms,
    estimated_indices,
    implied_rotation,
    refine,
    with_prism,
)
from calib.selfcal.screening import blur_problem, exposure_problem, sharpness, stale_problem, thumbnail, thumbnail_similarity
from calib.selfcal.wide_field import FieldSearch, SeedLens, search_field, seed_lens

MIN_TRACKS = 30
# Groups matched by SIFT before the rest are tracked from predicted coarse maps
# (``calib.selfcal.prediction``): two, so that their four or more moves span the stage's
# directions and both cores are busy while they are tracked.
REFERENCE_GROUPS = 2
# A frame tracked from a predicted coarse map keeps its tracks when at least this share of
# the base corners that land inside it were tracked; otherwise it is matched by SIFT.
# Measured over ten paper-camera renders: 0.95-0.99 of them from a predicted map (120
# frames), 0.95-0.98 from a SIFT one (40 frames).
PREDICTED_TRACKED_SHARE = 0.7
# A predictor that fits its reference frames this well (px) maps as well as the SIFT map does
# after its first Lucas-Kanade pass (an undistorted lens: within 0.2 px of the final
# homography, against SIFT's 2.5 px), so that pass is left out.
EXACT_PREDICTION_PX = 1.0
# Otherwise the first pass searches from this pyramid level (a 21 px window there reaches
# about 80 px at full resolution): a distorting lens leaves predicted maps up to 34 px off at
# the image's corners (measured on the image benchmark's realistic camera).
PREDICTED_FIRST_LEVEL = 3
# s2 / s1 of H / sigma - I (normalised coordinates) above which a frame is not a translation
# of its base at all. Measured on rendered frames: a pure translation gives 1e-5 without
# distortion but 0.09 with k1 = -0.08 (the homography absorbs the lens), a 0.5 degree turn
# adds 0.015; so this screen only catches gross changes, and the subtle ones are caught by
# their reprojection error after the refinement (``OUTLIER_FRAME_FACTOR``).
MAX_NON_TRANSLATION = 0.25
# A frame whose RMS reprojection error exceeds this multiple of the median frame's (and
# ``OUTLIER_FRAME_FLOOR_PX``) does not fit a pure translation by its recorded stage move:
# measured, a 0.1 degree camera turn during a move gives 1.7 px against 0.03 px.
OUTLIER_FRAME_FACTOR = 4.0
OUTLIER_FRAME_FLOOR_PX = 0.3
# Such a frame is named as turned when one small rotation of its camera accounts for at least
# this share of its residuals' mean square.
TURN_EXPLAINS = 0.8
MAX_ORTHOGONALITY_ERROR_DEG = 0.5
# Retracking stops when no parameter moved by more than this fraction of its 1-sigma, or
# is expected to move by more in all the passes still to come, or after MAX_RETRACK_PASSES.
# The bias shrinks geometrically (measured: shifts of 2.98, 1.15, 0.34, 0.12, 0.05 sigma, of
# alternating sign: Lucas-Kanade on the warped frame overstates the model's error by about a
# quarter), so the passes to come add up to shift * q / (1 - q), q the ratio of the last two
# shifts (RETRACK_CONTRACTION until two are known). The first pass takes RETRACK_FIRST_STEP
# of each measured correction, which cancels most of the overstatement; every later pass
# takes all of it, so the fixed point and the residuals the 1-sigma is scaled by are those of
# plain retracking. Measured on three 8-group renders: 2-3 passes instead of 4, the estimates
# within 0.1 sigma of the 4-pass ones.
RETRACK_CONVERGED_SIGMAS = 0.1
MAX_RETRACK_PASSES = 5
# Retracking passes that check every track forward and backward; the later ones measure again,
# forward only, the tracks the last pass kept. The check rejects corners whose texture
# Lucas-Kanade cannot follow both ways, which does not change between models that differ by
# hundredths of a pixel.
RECHECKED_RETRACK_PASSES = 1
RETRACK_FIRST_STEP = 0.78
RETRACK_CONTRACTION = 0.3
# Groups are tracked on this many threads (OpenCV releases the GIL; each group's tracks
# depend on nothing but its own frames, so the result does not depend on the scheduling).
TRACKING_THREADS = max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


@dataclass(frozen=True)
class CapturedFrame:
    """One frame of a sequence: the image, the read-back stage position (mm, stage axes),
    its group, its role in the group, and the name reports use for it. A subclass may read
    ``image`` from its file on each access (``rig.calibration``): the calibration reads it
    whenever it needs the pixels and holds them no longer than one group's tracking."""

    image: np.ndarray
    stage_position_mm: np.ndarray
    group: int
    role: Literal["base", "move"]
    name: str


@dataclass
class FrameReport:
    name: str
    group: int
    role: str
    used: bool = True
    reason: str | None = None
    sharpness: float = 0.0
    tentative_matches: int = 0  # SIFT matches to the base; 0 when the coarse map was predicted
    tracked: int = 0
    static_tracks: int = 0  # tracks left out for staying put on the sensor while the scene moved
    homography_rms_px: float = float("nan")
    non_translation: float = float("nan")
    residual_rms_px: float = float("nan")  # reprojection RMS in the final refinement (used frames)


@dataclass(frozen=True)
class SequenceCalibration(TranslationCalibration):
    """The linear and refined estimates, with a report per frame and what was left out."""

    frames: list[FrameReport] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    groups_used: list[int] = field(default_factory=list)
    image_size: tuple[int, int] = (0, 0)
    observations: list[Observations] = field(default_factory=list)  # the tracks the refinement used
    with_distortion: LensChoice = False  # the lens coefficients estimated (refine.distortion_terms), or "fisheye"
    frame_names: list[list[str]] = field(default_factory=list)  # per refined group: its base frame, then its moves
    lens_adequacy: LensAdequacy | None = None  # whether the lens model is enough, from the residuals' radial pattern
    lens_choice: str | None = None  # with_distortion="auto": which model and why
    sensor_field: SensorField | None = None  # the vignetting the tracks measured (divided out when ``applied``)

    def observation_names(self) -> list[str]:
        """The frame name of every observation of ``refined`` (its ``observed_px`` rows)."""
        return [self.frame_names[g][f] for g, f in zip(self.refined.observation_group, self.refined.observation_frame, strict=True)]

    def refit_without_skew(self) -> RefinedSolution:
        """The refinement rerun with skew held at 0 on the same tracks, for the formats and
        consumers (OpenCV's own functions, ROS, Kalibr, COLMAP, mrcal) that ignore K[0, 1]."""
        return refine(self.observations, seed=self.refined, with_distortion=self.with_distortion, fixed_skew=0.0)

    @property
    def frames_used(self) -> int:
        return sum(1 for f in self.frames if f.used)

    @property
    def frames_rejected(self) -> int:
        return sum(1 for f in self.frames if not f.used)


def non_translation(H: np.ndarray, image_size: tuple[int, int]) -> float:
    """s2 / s1 of H / sigma - I in normalised coordinates: 0 for a pure translation."""
    N = normalizing_transform(image_size)
    normalised = N @ H @ np.linalg.inv(N)
    singular_values = np.linalg.svd(normalised / sigma_from_minors(normalised) - np.eye(3), compute_uv=False)
    return float(singular_values[1] / singular_values[0])


_Group = tuple[CapturedFrame, list[CapturedFrame], np.ndarray]  # base, moved frames, moves (mm)


def _groups(frames: Sequence[CapturedFrame]) -> dict[int, _Group]:
    """(base, moves, moves from the base in mm) per group, validated before any tracking."""
    names = [f.name for f in frames]
    if len(set(names)) != len(names):
        raise SequenceError("frame names must be unique: reports refer to frames by name")
    grouped: dict[int, tuple[list[CapturedFrame], list[CapturedFrame]]] = {}
    for frame in frames:
        bases, moves = grouped.setdefault(frame.group, ([], []))
        (bases if frame.role == "base" else moves).append(frame)
    result = {}
    for group, (bases, moves) in grouped.items():
        if len(bases) != 1:
            raise SequenceError(f"group {group} has {len(bases)} base frames; each group needs exactly one")
        if len(moves) not in (2, 3):
            raise SequenceError(f"group {group} has {len(moves)} moved frames; each group needs 2 or 3")
        base_mm = np.asarray(bases[0].stage_position_mm, float)
        moves_mm = np.array([np.asarray(m.stage_position_mm, float) - base_mm for m in moves])
        _check_orthogonal(group, moves_mm)
        result[group] = (bases[0], moves, moves_mm)
    return result


def orthogonality_problem(moves_mm: Sequence[Sequence[float] | np.ndarray] | np.ndarray) -> str | None:
    """Why a group's moves cannot calibrate (one is zero, two are not orthogonal), or None."""
    moves = np.asarray(moves_mm, float)
    lengths = np.linalg.norm(moves, axis=1)
    if np.any(lengths == 0):
        return "a move of the group is zero"
    units = moves / lengths[:, None]
    for i in range(len(units)):
        for j in range(i + 1, len(units)):
            angle = float(np.degrees(np.arccos(np.clip(abs(units[i] @ units[j]), 0.0, 1.0))))
            if 90.0 - angle > MAX_ORTHOGONALITY_ERROR_DEG:
                return f"the stage moves of its frames are {angle:.2f} degrees apart, not orthogonal (within {MAX_ORTHOGONALITY_ERROR_DEG} degrees)"
    return None


def _check_orthogonal(group: int, moves_mm: np.ndarray) -> None:
    problem = orthogonality_problem(moves_mm)
    if problem:
        raise SequenceError(f"group {group}: {problem}")


class _ViewFrame(CapturedFrame):
    """A frame as the pinhole's view of a fisheye's seed lens shows it (``calib.selfcal.wide_field``)."""

    _frame: CapturedFrame
    _lens: SeedLens

    def __init__(self, frame: CapturedFrame, lens: SeedLens) -> None:
        # CapturedFrame is frozen: its fields are set as its own __init__ would.
        for attribute, value in (
            ("_frame", frame),
            ("_lens", lens),
            ("stage_position_mm", frame.stage_position_mm),
            ("group", frame.group),
            ("role", frame.role),
            ("name", frame.name),
        ):
            object.__setattr__(self, attribute, value)

    @property
    def image(self) -> np.ndarray:
        return self._lens.view(self._frame.image)


# The start of the reason a frame whose tracks no homography of a translation holds is rejected with.
NOT_A_TRANSLATION = "not a translation of base frame"


def _field_of_view(
    groups: dict[int, _Group], reports: dict[str, FrameReport], image_size: tuple[int, int], bent_too: bool = False
) -> FieldSearch | None:
    """The field search on the first group whose base and moves are usable (``bent_too``: and
    the moves rejected as not translations, which a fisheye's are), or None."""
    for base, moves, _ in (groups[g] for g in sorted(groups)):
        usable = [m for m in moves if reports[m.name].used or (bent_too and (reports[m.name].reason or "").startswith(NOT_A_TRANSLATION))]
        if reports[base.name].used and usable:
            try:
                return search_field(
                    tracking.describe(functools.partial(_pixels, base)),
                    [tracking.describe(functools.partial(_pixels, m)) for m in usable],
                    image_size,
                )
            except CalibrationError:
                return None
    return None


def _fisheye_hint(groups: dict[int, _Group], reports: dict[str, FrameReport], image_size: tuple[int, int]) -> str:
    """When an OpenCV model held fixed cannot start because the lens is a fisheye: the words
    that say so and how to calibrate it, else nothing."""
    search = _field_of_view(groups, reports, image_size, bent_too=True)
    if search is None or not search.fisheye:
        return ""
    return (
        f"the lens looks like a fisheye ({search.words()}), which OpenCV's polynomial cannot start from:"
        ' calibrate it with [calibration] lens_model = "fisheye" or "auto"; '
    )


def calibrate_sequence(
    frames: Sequence[CapturedFrame],
    with_distortion: LensChoice | Literal["auto"] = False,
    max_tracks_per_group: int = 800,
    progress: ProgressCallback = no_progress,
) -> SequenceCalibration:
    """Track, check, solve linearly and refine; see the module docstring. ``with_distortion``:
    the lens coefficients to estimate (``refine.distortion_terms``), ``"fisheye"`` (started
    through ``calib.selfcal.wide_field``'s seed lens), or ``"auto"``: the fisheye when the
    field search finds one, else k1 k2 p1 p2, grown to k3 and then k3 and the rational k4 while
    the residuals show a radial pattern and the added coefficients are significant, then the
    thin prism's s1..s4 when the residuals turn with the direction around the principal point
    (``_grown_lens_model``).

    Raises ValueError for a malformed sequence (the message names the group), and
    DegenerateMotionError when too few usable groups remain (naming what was rejected).
    """
    if not frames:
        raise SequenceError("the sequence has no frames")
    auto = with_distortion == "auto"
    if isinstance(with_distortion, str) and with_distortion not in ("auto", FISHEYE):
        raise ValueError(
            f"with_distortion is False, True, 4, 5, 6, 8, a tuple of coefficient indices, 'fisheye' or 'auto', not {with_distortion!r}"
        )
    terms: LensChoice
    if auto:
        terms = DEFAULT_LENS_TERMS
    elif with_distortion == FISHEYE or isinstance(with_distortion, tuple):
        terms = with_distortion
        estimated_indices(terms)  # a malformed choice is refused before any tracking
    else:
        terms = distortion_terms(with_distortion)
    groups = _groups(frames)
    reports, image_size = _screen_frames(frames)
    lens: SeedLens | None = None
    field_search = _field_of_view(groups, reports, image_size) if auto or terms == FISHEYE else None
    if terms == FISHEYE and field_search is None:
        raise CalibrationError("the fisheye cannot be started: too few SIFT matches between the first group's frames")
    if field_search is not None and (terms == FISHEYE or field_search.fisheye):
        terms, lens = FISHEYE, seed_lens(field_search, image_size)
        raw_frames = {f.name: f for f in frames}
        groups = _groups([_ViewFrame(f, lens) for f in frames])
    accepted: dict[int, _GroupTracks] = {}
    outliers: dict[str, _Outlier] = {}
    messages: list[str] = []
    ordered = sorted(groups.items())
    with ThreadPoolExecutor(max_workers=TRACKING_THREADS, thread_name_prefix="tracking") as pool:
        tracked: list[_GroupTracks | None] = []

        def track_all(items: list[tuple[int, _Group]], predictor: MovePredictor | None) -> None:
            for tracks in pool.map(
                lambda item: _track_group(item[1][0], item[1][1], item[1][2], reports, image_size, max_tracks_per_group, predictor),
                items,
            ):
                tracked.append(tracks)
                progress("tracking features", len(tracked), len(groups))

        # The first groups are matched by SIFT; the rest are tracked from the coarse maps
        # their stage moves predict, when those groups show a plane under pure translation.
        # Always the same groups, so the result does not depend on the scheduling.
        track_all(ordered[:REFERENCE_GROUPS], None)
        references = [t.reference() for t in tracked if t is not None]
        predictor = MovePredictor.from_groups(references, image_size) if len(references) == REFERENCE_GROUPS else None
        track_all(ordered[REFERENCE_GROUPS:], predictor)
    for (group, (base, _, _)), tracks in zip(ordered, tracked, strict=True):
        if tracks is None:
            messages.append(f"group {group} dropped: {reports[base.name].reason or 'none of its moved frames is usable'}")
        else:
            accepted[group] = tracks if lens is None else tracks.in_frames(lens, raw_frames)
    while True:
        for group in list(accepted):
            usable = [i for i, name in enumerate(accepted[group].names) if reports[name].used]
            if len(usable) < 2:
                for name in accepted[group].names:
                    if reports[name].used:
                        _reject(reports[name], "its group has fewer than two usable moves left")
                del accepted[group]
                messages.append(f"group {group} dropped: fewer than two usable moved frames remain")
            elif len(usable) < len(accepted[group].names):
                accepted[group] = accepted[group].subset(usable)
        rejected = [r for r in reports.values() if not r.used]
        summary = _rejection_summary(reports)
        try:
            linear = linear_intrinsics([t.homographies for t in accepted.values()], image_size=image_size)
        except DegenerateMotionError as error:
            hint = _fisheye_hint(groups, reports, image_size) if lens is None and not auto else ""
            raise DegenerateMotionError(f"{hint}{error}{f' ({summary})' if rejected else ''}", error.missing_groups) from None
        observations = [t.observations() for t in accepted.values()]
        progress("refining", 0, 1)
        homographies = [t.homographies for t in accepted.values()]
        if lens is None:
            refined = refine(observations, seed=linear, with_distortion=terms, homographies=homographies)
        else:
            refined = _fisheye_from_view(accepted, lens, linear, homographies)
            linear = dataclasses.replace(linear, K=lens.frame_intrinsics(linear.K))
        if not _reject_inconsistent_frames(refined, accepted, reports, outliers):
            break
    _name_outlier_causes(refined, accepted, reports, outliers)
    sensor = _measured_field(accepted, image_size)
    field = None
    if sensor is not None and sensor.applied:
        field = sensor.at_size(*image_size)
        messages.append(sensor.message())
    refined = _retrack_until_still(refined, accepted, terms, image_size, progress, field)
    adequacy = _adequacy(refined)
    lens_choice = None
    if auto and lens is not None and field_search is not None:
        lens_choice = f"lens model fisheye (k1 k2 k3 k4) chosen: {field_search.words()}"
    elif auto:
        refined, adequacy, terms, lens_choice = _grown_lens_model(refined, adequacy, terms, accepted, image_size, progress, field)
    progress("refining", 1, 1)
    for tracks, values in zip(accepted.values(), refined.frame_rms_px, strict=True):
        for name, rms in zip([tracks.base_name, *tracks.names], values, strict=False):
            reports[name].residual_rms_px = float(rms)
    if rejected:
        messages.insert(0, _rejection_summary(reports))  # the reasons as completed by _name_outlier_causes
        messages.append(f"calibrated from {len(accepted)} of {len(groups)} groups")
    static = [(r.name, r.static_tracks) for r in reports.values() if r.static_tracks]
    if static:
        frames_named = ", ".join(f"{name}: {count}" for name, count in static)
        messages.append(
            f"{sum(c for _, c in static)} tracks left out for staying where they were on the sensor while the scene moved"
            f" (dust, a hot pixel or a mark on the window, not the scene): {frames_named}"
        )
    if lens_choice is not None and terms != DEFAULT_LENS_TERMS:  # the default needs no line; calibration.json says why
        messages.append(lens_choice)
    warning = adequacy.warning(lens_model_words(terms))
    if warning is not None:
        messages.append(warning)
    return SequenceCalibration(
        linear=linear,
        refined=refined,
        observations=[t.observations() for t in accepted.values()],
        with_distortion=terms,
        frame_names=[[t.base_name, *t.names] for t in accepted.values()],
        frames=list(reports.values()),
        messages=messages,
        groups_used=list(accepted),
        image_size=image_size,
        lens_adequacy=adequacy,
        lens_choice=lens_choice,
        sensor_field=sensor,
    )


DEFAULT_LENS_TERMS = 4  # k1 k2 p1 p2, where "auto" starts
# The models "auto" grows through: and k3, then and the rational k4 (refine.py says why not k5 k6).
AUTO_LENS_TERMS = (4, 5, 6)
# A larger lens model is taken when its added coefficients are this unlikely to be zero (a
# Wald test on their covariance), the adequacy check's own threshold.
LARGER_MODEL_SIGNIFICANCE = ADEQUACY_SIGNIFICANCE


def _adequacy(refined: RefinedSolution) -> LensAdequacy:
    return lens_adequacy(refined.observed_px, refined.residual_px, refined.K[:2, 2])


def lens_model_words(terms: LensChoice) -> str:
    if terms == FISHEYE:
        return "the fisheye's k1 k2 k3 k4"
    return " ".join(distortion_names(terms)) if terms else "a distortion-free pinhole"


def _grown_lens_model(
    refined: RefinedSolution,
    adequacy: LensAdequacy,
    terms: LensChoice,
    accepted: dict[int, _GroupTracks],
    image_size: tuple[int, int],
    progress: ProgressCallback,
    field: np.ndarray | None,
) -> tuple[RefinedSolution, LensAdequacy, LensChoice, str]:
    """``"auto"``'s choice: the smallest of k1 k2 p1 p2, with k3, with k3 and k4 whose residuals
    show no significant radial pattern (``adequacy``, however small: the warning also asks
    that it be a tenth of the RMS), then with the thin prism's s1..s4 while a pattern that turns
    with the direction remains; a larger one taken only when its added coefficients are
    significant (so a narrow lens keeps four); the refinement, its adequacy, the model and a
    line saying which model and why."""
    observations = [t.observations() for t in accepted.values()]
    homographies = [t.homographies for t in accepted.values()]
    reason = ""
    while True:
        radial = [n for n in AUTO_LENS_TERMS if n > distortion_terms(terms)] if isinstance(terms, int) else []
        if adequacy.significant and radial:
            larger: LensChoice = radial[0]
            pattern = "radial pattern"
        elif adequacy.azimuthally_significant and not set(PRISM_INDICES) <= set(estimated_indices(terms)):
            larger = with_prism(terms)
            pattern = "pattern that turns with the direction"
        else:
            break
        progress(f"trying the lens model {lens_model_words(larger)}", 0, 1)
        kept = distortion_names(terms)
        added_at = [i for i, name in enumerate(distortion_names(larger)) if name not in kept]
        names = " ".join(distortion_names(larger)[i] for i in added_at)
        undetermined = (
            f"lens model {lens_model_words(terms)}: the residuals' {pattern} remains, but {names} cannot be"
            " told apart from the other coefficients by these moves (the refinement with them is rank deficient)"
        )
        added = [len(PARAMETER_NAMES) + i for i in added_at]
        try:
            candidate = refine(observations, seed=refined, with_distortion=larger, homographies=homographies)
            values = np.asarray(candidate.distortion, float)[[estimated_indices(larger)[i] for i in added_at]]
            chi2 = float(values @ np.linalg.solve(candidate.covariance[np.ix_(added, added)], values))
        except (CalibrationError, np.linalg.LinAlgError):
            return refined, adequacy, terms, undetermined
        from scipy.special import chdtrc

        p_value = float(chdtrc(len(added), chi2))
        odds = f"p = {p_value:.2g}" if p_value >= 1e-12 else "p < 1e-12"
        if p_value >= LARGER_MODEL_SIGNIFICANCE:
            return (
                refined,
                adequacy,
                terms,
                (
                    f"lens model {lens_model_words(terms)}: the residuals' {pattern} remains, but {names} added to it"
                    f" are not significant (chi-squared {chi2:.1f} for {len(added)}, {odds})"
                ),
            )
        try:
            grown = _retrack_until_still(candidate, accepted, larger, image_size, progress, field)
        except CalibrationError:
            # The tracks were measured again through the larger model: measure them through the
            # one kept, so that the result and its tracks agree.
            refined = _retrack_until_still(refined, accepted, terms, image_size, progress, field)
            return refined, _adequacy(refined), terms, undetermined
        refined, terms = grown, larger
        adequacy = _adequacy(refined)
        reason = f"{reason}{'; ' if reason else ''}{names} significant (chi-squared {chi2:.0f} for {len(added)}, {odds})"
    if reason:
        left = "and no pattern left" if adequacy.adequate else "and the largest auto grows to"
        return refined, adequacy, terms, f"lens model {lens_model_words(terms)} chosen: {reason}, {left}"
    return refined, adequacy, terms, f"lens model {lens_model_words(terms)}: the residuals show no radial pattern"


def _retrack_until_still(
    refined: RefinedSolution,
    accepted: dict[int, _GroupTracks],
    with_distortion: LensChoice,
    image_size: tuple[int, int],
    progress: ProgressCallback,
    field: np.ndarray | None,
) -> RefinedSolution:
    """Track again through each refined model until the refinement stops moving. Tracking
    through a homography bends where the lens does (measured on the realistic benchmark
    camera: fu off by 4e-5 of f), and Lucas-Kanade on the warped frame overstates the
    model's remaining error by about a quarter (measured on the demo's rendered scenes: fu
    -0.015 px after the first pass, +0.004 after one retrack, 0.7 sigma on every scene
    alike), so one retrack leaves a bias; at the fixed point the model and the tracks agree
    and that bias is gone. ``field``: the sensor's brightness field the frames are divided
    by (``calib.selfcal.flat_field``), if one is."""
    shifts: list[float] = []
    for retrack in range(1, MAX_RETRACK_PASSES + 1):
        with ThreadPoolExecutor(max_workers=TRACKING_THREADS, thread_name_prefix="tracking") as pool:
            step = RETRACK_FIRST_STEP if retrack == 1 else 1.0
            model = MotionModel(refined, image_size)
            recheck = retrack <= RECHECKED_RETRACK_PASSES
            retracked = pool.map(functools.partial(_retrack_group, model, step, recheck, field), enumerate(accepted.values()))
            for index, _ in enumerate(retracked):
                progress(f"tracking through the refined model (pass {retrack})", index + 1, len(accepted))
        progress(f"refining (pass {retrack})", 0, 1)
        previous = refined
        refined = refine(
            [t.observations() for t in accepted.values()],
            seed=refined,
            with_distortion=with_distortion,
            homographies=[t.homographies for t in accepted.values()],
        )
        shift = _shift_in_sigmas(previous, refined)
        # The first pass's shift (a partial step) says nothing of the later passes' ratio.
        if retrack > 1 and (shift < RETRACK_CONVERGED_SIGMAS or _shift_to_come(shifts[1:], shift) < RETRACK_CONVERGED_SIGMAS):
            break
        shifts.append(shift)
    return refined


@dataclass
class _GroupTracks:
    """The usable moved frames of a group: names, moves, tracked points, homographies, and
    the features the second tracking pass needs."""

    base_name: str
    base_mm: np.ndarray
    base_features: tracking.FrameFeatures
    base_points: np.ndarray
    names: list[str]
    moves_mm: np.ndarray
    moved_points: np.ndarray
    homographies: list[np.ndarray]
    moved_features: list[tracking.FrameFeatures]
    # A fisheye's tracks as first measured in its seed lens's pinhole view (base, moved), for
    # the seed; the homographies are of the view too (``calib.selfcal.wide_field``).
    view: tuple[np.ndarray, np.ndarray] | None = None

    def subset(self, keep: list[int]) -> _GroupTracks:
        return _GroupTracks(
            self.base_name,
            self.base_mm,
            self.base_features,
            self.base_points,
            [self.names[i] for i in keep],
            self.moves_mm[keep],
            self.moved_points[keep],
            [self.homographies[i] for i in keep],
            [self.moved_features[i] for i in keep],
            None if self.view is None else (self.view[0], self.view[1][keep]),
        )

    def in_frames(self, lens: SeedLens, frames: dict[str, CapturedFrame]) -> _GroupTracks:
        """The tracks measured in the seed lens's view carried to the frames' own pixels, with
        the frames' own features for the tracking passes through the refined model."""
        return _GroupTracks(
            self.base_name,
            self.base_mm,
            tracking.describe(functools.partial(_pixels, frames[self.base_name])),
            lens.to_frame(self.base_points),
            list(self.names),
            self.moves_mm,
            lens.to_frame(self.moved_points),
            self.homographies,
            [tracking.describe(functools.partial(_pixels, frames[name])) for name in self.names],
            (self.base_points, self.moved_points),
        )

    def view_observations(self) -> Observations:
        assert self.view is not None
        base, moved = self.view
        seen = np.any(np.all(np.isfinite(moved), axis=2), axis=0)
        return Observations(base[seen], moved[:, seen], self.moves_mm)

    def reference(self) -> ReferenceGroup:
        return ReferenceGroup(self.base_mm, self.moves_mm, self.homographies)

    def retrack(
        self, model: MotionModel, group_index: int, step: float = 1.0, recheck: bool = True, field: np.ndarray | None = None
    ) -> None:
        """Replace the tracks by ones measured through the refined model of each move; without
        ``recheck``, only the tracks kept by the last pass are measured again, forward only
        (``RECHECKED_RETRACK_PASSES``); ``field`` the sensor's brightness field to divide the
        frames by, if any."""
        for frame, move in enumerate(self.moves_mm):
            # A track is read back through the map the frame was warped by (motion_map says why).
            move_map = model.move_map(group_index, move)
            warped = move_map.warp_back(tracking.flattened(self.moved_features[frame].gray, field))
            self.moved_points[frame] = tracking.track_through_map(
                self.base_features,
                self.base_points,
                warped,
                move_map.at,
                step=step,
                checked=None if recheck else np.all(np.isfinite(self.moved_points[frame]), axis=1),
                field=field,
            )

    def observations(self) -> Observations:
        seen = np.any(np.all(np.isfinite(self.moved_points), axis=2), axis=0)
        return Observations(self.base_points[seen], self.moved_points[:, seen], self.moves_mm)


def _fisheye_from_view(
    accepted: dict[int, _GroupTracks], lens: SeedLens, linear: LinearSolution, homographies: list[list[np.ndarray]]
) -> RefinedSolution:
    """The fisheye refined on the frames' pixels, seeded by a refinement of the tracks in the
    seed lens's view (k1 k2 p1 p2 there, for what the seed lens leaves): its rotation and
    planes, the seed lens's K and the equidistant lens (k1..k4 at zero)."""
    in_view = refine([t.view_observations() for t in accepted.values()], seed=linear, with_distortion=True, homographies=homographies)
    seed = dataclasses.replace(in_view, K=lens.frame_K, distortion=np.zeros(4), lens_model=FISHEYE)
    return refine([t.observations() for t in accepted.values()], seed=seed, with_distortion=FISHEYE, homographies=homographies)


def _retrack_group(model: MotionModel, step: float, recheck: bool, field: np.ndarray | None, indexed: tuple[int, _GroupTracks]) -> None:
    index, tracks = indexed
    tracks.retrack(model, index, step, recheck, field)


def _measured_field(accepted: dict[int, _GroupTracks], image_size: tuple[int, int]) -> SensorField | None:
    groups = [
        TrackedGroup(t.base_features.pixels, t.base_points, [f.pixels for f in t.moved_features], t.moved_points) for t in accepted.values()
    ]
    return measure_sensor_field(groups, image_size)


def _rejection_summary(reports: dict[str, FrameReport]) -> str:
    rejected = [r for r in reports.values() if not r.used]
    return f"{len(rejected)} of {len(reports)} frames rejected: " + "; ".join(f"{r.name}: {r.reason}" for r in rejected)


@dataclass(frozen=True)
class _FrameLook:
    """What screening needs of one frame, read once: its size, sharpness, exposure problem
    and thumbnail."""

    size: tuple[int, ...]
    sharpness: float
    exposure_problem: str | None
    thumbnail: np.ndarray


def _look(frame: CapturedFrame) -> _FrameLook:
    image = frame.image
    return _FrameLook(image.shape[:2], sharpness(tracking.to_gray8(image)), exposure_problem(image), thumbnail(image))


def _screen_frames(frames: Sequence[CapturedFrame]) -> tuple[dict[str, FrameReport], tuple[int, int]]:
    """A report per frame, with the black, saturated, featureless, blurred and stale ones
    rejected (stale: the same view as the frame captured before it, although the stage
    moved), and the frames' (width, height). Reads each frame once, and raises ValueError
    when frames differ in size."""
    reports = {f.name: FrameReport(f.name, f.group, f.role) for f in frames}
    with ThreadPoolExecutor(max_workers=TRACKING_THREADS, thread_name_prefix="screening") as pool:
        looks = list(pool.map(_look, frames))
    size = looks[0].size
    for index, (frame, look) in enumerate(zip(frames, looks, strict=True)):
        if look.size != size:
            raise SequenceError(f"{frame.name} is {look.size[1]}x{look.size[0]}, the others {size[1]}x{size[0]}")
        reports[frame.name].sharpness = look.sharpness
        problem = look.exposure_problem
        if problem is None and index > 0:
            previous = frames[index - 1]
            moved = float(np.linalg.norm(np.asarray(frame.stage_position_mm) - np.asarray(previous.stage_position_mm)))
            problem = stale_problem(thumbnail_similarity(looks[index - 1].thumbnail, look.thumbnail), moved, previous.name)
        if problem:
            _reject(reports[frame.name], problem)
    reference = float(np.median([r.sharpness for r in reports.values() if r.used] or [0.0]))
    for report in reports.values():
        problem = blur_problem(report.sharpness, reference) if report.used else None
        if problem:
            _reject(report, problem)
    return reports, (int(size[1]), int(size[0]))


def _pixels(frame: CapturedFrame) -> np.ndarray:
    """A frame's pixels, read again each time when the frame reads them from its file."""
    return frame.image


def _track_group(
    base: CapturedFrame,
    moves: list[CapturedFrame],
    moves_mm: np.ndarray,
    reports: dict[str, FrameReport],
    image_size: tuple[int, int],
    max_tracks: int,
    predictor: MovePredictor | None = None,
) -> _GroupTracks | None:
    """Track the base frame's corners into each usable moved frame, rejecting by name."""
    if not reports[base.name].used:
        for move in moves:
            _reject(reports[move.name], f"its group's base frame {base.name} was rejected")
        return None
    base_mm = np.asarray(base.stage_position_mm, float)
    base_features = tracking.describe(functools.partial(_pixels, base))
    corners = tracking.base_corners(base_features, max_corners=max_tracks)
    kept = []
    for index, move in enumerate(moves):
        report = reports[move.name]
        if not report.used:
            continue
        try:
            move_features = tracking.describe(functools.partial(_pixels, move))
            tracked = _predicted_tracks(predictor, base_features, move_features, corners, base_mm, moves_mm[index], image_size)
            if tracked is None:
                tracked = tracking.track(base_features, move_features, corners)
        except CalibrationError as error:
            _reject(report, f"not matched to base frame {base.name}: {error}")
            continue
        report.tentative_matches, report.tracked, report.static_tracks = tracked.tentative_matches, tracked.tracked, tracked.static
        report.homography_rms_px = tracked.rms_px
        report.non_translation = non_translation(tracked.homography, image_size)
        if report.non_translation > MAX_NON_TRANSLATION:
            tracked = _checked_at_the_centre(tracked, corners, image_size)
            report.non_translation = non_translation(tracked.homography, image_size)
        if tracked.tracked < MIN_TRACKS:
            _reject(report, f"too few tracked points ({tracked.tracked}, at least {MIN_TRACKS} needed)")
        elif report.non_translation > MAX_NON_TRANSLATION:
            _reject(
                report,
                f"{NOT_A_TRANSLATION} {base.name} (rotation residual {report.non_translation:.3f}"
                f" > {MAX_NON_TRANSLATION}): the camera turned or the scene changed",
            )
        else:
            kept.append((index, tracked, move_features))
    if not kept:
        return None
    return _GroupTracks(
        base.name,
        base_mm,
        base_features,
        corners,
        [moves[i].name for i, _, _ in kept],
        moves_mm[[i for i, _, _ in kept]],
        np.array([t.moved_points for _, t, _ in kept]),
        [t.homography for _, t, _ in kept],
        [f for _, _, f in kept],
    )


# A strong lens bends a whole frame's homography away from a translation's (the rotation
# residual of a wide lens, k1 -0.28 at f = 1000 on 1024^2, reached 0.27-0.49 against the 0.25
# limit); its bending grows as the radius cubed, so a frame that fails the check is checked
# again on the tracks within this share of the half-diagonal of the centre, where it is an
# eighth as large, and the linear start uses that homography.
CENTRE_SHARE = 0.5
CENTRE_MIN_TRACKS = 30


def _checked_at_the_centre(tracked: tracking.FrameTracks, corners: np.ndarray, image_size: tuple[int, int]) -> tracking.FrameTracks:
    """The tracks with their homography fitted to the central ones (``CENTRE_SHARE``), or as
    they were when too few are there."""
    width, height = image_size
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    reach = CENTRE_SHARE * float(np.hypot(width, height)) / 2
    moved = tracked.moved_points
    seen = np.all(np.isfinite(moved), axis=1)
    central = seen.copy()
    central[seen] = (np.linalg.norm(corners[seen] - centre, axis=1) < reach) & (np.linalg.norm(moved[seen] - centre, axis=1) < reach)
    if central.sum() < CENTRE_MIN_TRACKS:
        return tracked
    fit = fit_homography(corners[central], moved[central], robust=True, inlier_threshold_px=3.0)
    return dataclasses.replace(tracked, homography=fit.H)


def _predicted_tracks(
    predictor: MovePredictor | None,
    base: tracking.FrameFeatures,
    moved: tracking.FrameFeatures,
    corners: np.ndarray,
    base_mm: np.ndarray,
    move_mm: np.ndarray,
    image_size: tuple[int, int],
) -> tracking.FrameTracks | None:
    """The tracks from the coarse map the stage move predicts, or None (SIFT is then used)
    when there is no prediction or its tracks keep under PREDICTED_TRACKED_SHARE of the
    corners that land inside the moved frame: a coarse map off by more than Lucas-Kanade
    reaches loses most of them."""
    if predictor is None:
        return None
    coarse = predictor.homography(base_mm, move_mm)
    if coarse is None:
        return None
    later = tracking.TRACK_PYRAMID_LEVELS[1:]
    levels = later if predictor.fit_error_px <= EXACT_PREDICTION_PX else (PREDICTED_FIRST_LEVEL, *later)
    try:
        tracked = tracking.track(base, moved, corners, coarse=coarse, levels=levels)
    except CalibrationError:
        return None
    landed = transfer(tracked.homography, corners)
    inside = np.sum(np.all((landed >= 0) & (landed <= np.array(image_size) - 1), axis=1))
    return tracked if tracked.tracked >= max(MIN_TRACKS, PREDICTED_TRACKED_SHARE * inside) else None


@dataclass(frozen=True)
class _Outlier:
    """A moved frame rejected as not a pure translation, kept to name its cause later."""

    group: int
    base_points: np.ndarray
    moved_points: np.ndarray
    move_mm: np.ndarray


def _reject_inconsistent_frames(
    refined: RefinedSolution, accepted: dict[int, _GroupTracks], reports: dict[str, FrameReport], outliers: dict[str, _Outlier]
) -> bool:
    """Reject the frames whose reprojection error marks them as not a pure translation by
    their recorded move (keeping moved ones in ``outliers``); True when any was rejected (the
    solve is then repeated)."""
    per_frame = [
        (group, position, rms) for group, values in zip(accepted, refined.frame_rms_px, strict=True) for position, rms in enumerate(values)
    ]
    median = float(np.median([rms for _, _, rms in per_frame]))
    limit = max(OUTLIER_FRAME_FACTOR * median, OUTLIER_FRAME_FLOOR_PX)
    changed = False
    for group, position, rms in per_frame:
        if rms <= limit:
            continue
        tracks = accepted[group]
        reason = f"does not fit a pure translation by its recorded stage move (reprojection RMS {rms:.2f} px, median frame {median:.2f} px)"
        if position == 0:
            _reject(reports[tracks.base_name], f"{reason}: the camera turned, the stage missed its position, or the scene moved")
            for name in tracks.names:
                if reports[name].used:
                    _reject(reports[name], f"its group's base frame {tracks.base_name} was rejected")
        else:
            name = tracks.names[position - 1]
            _reject(reports[name], reason)
            outliers[name] = _Outlier(group, tracks.base_points, tracks.moved_points[position - 1].copy(), tracks.moves_mm[position - 1])
        changed = True
    return changed


def _name_outlier_causes(
    refined: RefinedSolution, accepted: dict[int, _GroupTracks], reports: dict[str, FrameReport], outliers: dict[str, _Outlier]
) -> None:
    """Complete each rejected moved frame's reason: the camera's turn against the final model
    when one small rotation explains its residuals, else the possible causes."""
    index = {group: i for i, group in enumerate(accepted)}
    for name, outlier in outliers.items():
        report = reports[name]
        turn = (
            implied_rotation(refined, index[outlier.group], outlier.base_points, outlier.moved_points, outlier.move_mm)
            if outlier.group in index
            else None
        )
        if turn is not None and turn.explained >= TURN_EXPLAINS:
            x, y, z = np.degrees(turn.rotation_rad)
            cause = (
                f"the camera turned by {turn.angle_deg:.3f} degrees (about its x {x:+.3f}, y {y:+.3f}, z {z:+.3f}) against"
                f" its base frame, which explains {100 * turn.explained:.0f}% of it: a loose mount, or a stage that tilts as it moves"
            )
        else:
            cause = "the camera turned, the stage missed its position, or the scene moved"
        report.reason = f"{report.reason}: {cause}"


def _shift_in_sigmas(previous: RefinedSolution, current: RefinedSolution) -> float:
    """The largest change of an estimated parameter between two refinements, in its 1-sigma."""
    before = np.concatenate([previous.parameters(), previous.distortion])
    after = np.concatenate([current.parameters(), current.distortion])
    lens_names = coefficient_names(current.lens_model)[: len(current.distortion)]
    sigma = np.array([current.std.get(name, 0.0) for name in (*PARAMETER_NAMES, *lens_names)])
    estimated = sigma > 0
    return float(np.max(np.abs(after - before)[estimated] / sigma[estimated])) if estimated.any() else 0.0


def _shift_to_come(earlier_full_passes: list[float], shift: float) -> float:
    """What the retracking passes still to come will move the parameters by, in sigmas, if
    they keep shrinking the shift by the ratio the last two full passes showed (or by
    RETRACK_CONTRACTION when this is the first; inf when the shift did not shrink)."""
    ratio = shift / earlier_full_passes[-1] if earlier_full_passes else RETRACK_CONTRACTION
    if ratio >= 1.0:
        return float("inf")
    return shift * ratio / (1.0 - ratio)


def _reject(report: FrameReport, reason: str) -> None:
    report.used = False
    report.reason = reason
