"""Validation by reconstruction (paper 000, section 5.3.2): the scene rebuilt in 3-D from the
stage's known moves and a calibration, its planes found and measured.

The paper checks its intrinsics by reconstructing two perpendicular planes of a calibration
block and measuring the angle between them (90.4 against 90 degrees). Here every group of a
session is a stereo rig whose baseline the stage knows: for a base frame and a moved frame,
the camera moved by ``t = R M d`` in its own axes (R the calibration's stage-to-camera
rotation, M the stage's axis map, d the reported move), so a point seen at ideal ray x_b in
the base frame and x_m in the moved one is ``lambda x_b`` with ``lambda x_b - t = mu x_m``.
A calibration that is wrong in fu/fv, skew or the principal point shears and stretches the
rebuilt scene, and the angle between two walls shows it; a wrong scale (the stage's) shows in
a known distance.

Matching: SIFT on half-size copies, Lowe's ratio test, one-to-one, kept when the match lies
on its epipolar line (the line through the focus of expansion the known move predicts), then
refined by pyramidal Lucas-Kanade at full resolution from the SIFT position and checked
forward-backward and on the epipolar line again. No homography is assumed, so any number of
planes (or any surface) can be in view.

Planes: found by RANSAC one after another on all groups' points together (in the stage's
axes, origin at the camera centre with the stage at zero), each point then assigned to its
nearest plane and every plane refitted by orthogonal regression without the points beyond
3.5 robust sigma.

Uncertainty, two parts added in quadrature:
- statistical: each group rebuilds the scene on its own, so the spread of a quantity over the
  groups, divided by sqrt(groups), holds the tracking noise and every per-stop error of the
  stage (repeatability, error motion);
- calibration: the calibration's own uncertainty, by drawing its parameters from its total
  covariance (statistical and the stage terms of its error budget) and the stage's axis map
  from its stated uncertainty, rebuilding and refitting with the plane assignment held.
  (The axis map's draws are independent of the intrinsics' draws, though the calibration's
  intrinsics move with the axis map; the stage's scale enters a distance directly, and that
  is what the draw carries.) The stage-to-camera rotation's own uncertainty is not drawn: the
  angles and distances are invariant to a rotation of the whole rebuilt scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from calib.camera import CameraModel
from calib.errors import CalibrationError
from calib.selfcal.sequence import CapturedFrame
from calib.selfcal.stage_geometry import StageGeometry
from calib.selfcal.tracking import LK_CRITERIA, LK_WINDOW, ratio_matches, sift_on_copy, to_gray8

MATCH_SIDE_PX = 640  # SIFT runs on copies this size: 4x faster than full size, matches refined after
SIFT_FEATURES = 2000
RATIO = 0.8
COARSE_EPIPOLAR_PX = 3.0  # on the full-size image, for the SIFT positions
MAX_FB_PX = 0.2
MIN_EPIPOLAR_PX = 0.5
MIN_PARALLAX_PX = 20.0  # closer to the focus of expansion the depth is noise
PLANE_SHARE = 0.08  # a plane needs this share of the points (after the planes before it)
MIN_PLANE_POINTS = 60
MAX_PLANES = 4
MIN_GROUPS = 3  # the statistical 1-sigma is the spread over the groups
RANSAC_ITERATIONS = 400
ROBUST_SIGMAS = 3.5
CALIBRATION_DRAWS = 100
WARP_PITCH_PX = 8
RETRACKING_PASSES = 2


class ValidationError(CalibrationError):
    """A session that cannot be rebuilt: too few matches or no plane, with what to do."""


@dataclass(frozen=True)
class PointPairs:
    """Matched points of base and moved frames: per pair its group, the pixels in the base
    and in the moved frame, the base's reported stage position and the reported move (mm)."""

    group: np.ndarray
    pair: np.ndarray  # the frame pair's index (``frame_pairs``)
    base_px: np.ndarray
    moved_px: np.ndarray
    base_mm: np.ndarray
    move_mm: np.ndarray

    @staticmethod
    def concatenate(parts: Sequence[PointPairs]) -> PointPairs:
        if not parts:
            return PointPairs(np.empty(0, int), np.empty(0, int), np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 3)), np.empty((0, 3)))
        return PointPairs(*(np.concatenate([getattr(p, name) for p in parts]) for name in FIELDS))

    def __len__(self) -> int:
        return len(self.group)

    def subset(self, keep: np.ndarray) -> PointPairs:
        return PointPairs(*(getattr(self, name)[keep] for name in FIELDS))


FIELDS = ("group", "pair", "base_px", "moved_px", "base_mm", "move_mm")


def _sift(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points, descriptors, _ = sift_on_copy(gray, MATCH_SIDE_PX, SIFT_FEATURES)
    return points, descriptors


def epipolar_distance_px(camera: CameraModel, base_px: np.ndarray, moved_px: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(N,) distance (pixels, at the focal length) of each moved point from the epipolar line
    of its base point, for a camera that moved by ``translation`` (its own axes)."""
    base = np.column_stack([camera.rays(base_px), np.ones(len(base_px))])
    moved = np.column_stack([camera.rays(moved_px), np.ones(len(moved_px))])
    lines = np.cross(np.asarray(translation, float), base)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(np.sum(lines * moved, axis=1)) / np.hypot(lines[:, 0], lines[:, 1]) * camera.K[1, 1]


def match_pair(
    base_gray: np.ndarray,
    moved_gray: np.ndarray,
    camera: CameraModel,
    translation: np.ndarray,
    base_features: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(base pixels, moved pixels) of the points matched between two frames of a camera that
    moved by ``translation`` (mm, its own axes) between them; see the module docstring."""
    base_points, base_descriptors = base_features if base_features is not None else _sift(base_gray)
    moved_points, moved_descriptors = _sift(moved_gray)
    if len(base_points) < 8 or len(moved_points) < 8:
        return np.empty((0, 2)), np.empty((0, 2))
    base_index, moved_index = ratio_matches(base_descriptors, moved_descriptors, RATIO)
    if len(base_index) == 0:
        return np.empty((0, 2)), np.empty((0, 2))
    moved_start, base_start = moved_points[moved_index], base_points[base_index]
    near = epipolar_distance_px(camera, base_start, moved_start, translation) < COARSE_EPIPOLAR_PX
    base_start, moved_start = base_start[near], moved_start[near]
    if len(base_start) < 8:
        return np.empty((0, 2)), np.empty((0, 2))
    start = base_start.astype(np.float32).reshape(-1, 1, 2)
    guess = moved_start.astype(np.float32).reshape(-1, 1, 2)
    flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    forward, status, _ = cv2.calcOpticalFlowPyrLK(
        base_gray, moved_gray, start, guess.copy(), winSize=LK_WINDOW, maxLevel=1, criteria=LK_CRITERIA, flags=flags
    )
    backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
        moved_gray, base_gray, forward, start.copy(), winSize=LK_WINDOW, maxLevel=1, criteria=LK_CRITERIA, flags=flags
    )
    good = (status.ravel() == 1) & (back_status.ravel() == 1) & (np.linalg.norm((backward - start).reshape(-1, 2), axis=1) < MAX_FB_PX)
    base_px, moved_px = base_start[good], forward.reshape(-1, 2).astype(float)[good]
    if len(base_px) < 8:
        return np.empty((0, 2)), np.empty((0, 2))
    distance = epipolar_distance_px(camera, base_px, moved_px, translation)
    spread = 1.4826 * float(np.median(distance))  # the distances are |normal|: their median is 0.67 sigma
    keep = distance < max(MIN_EPIPOLAR_PX, ROBUST_SIGMAS * spread)
    return base_px[keep], moved_px[keep]


@dataclass(frozen=True)
class FramePair:
    """A group's base frame and one of its moved frames, with the move as reported (mm)."""

    group: int
    base: CapturedFrame
    moved: CapturedFrame
    base_mm: np.ndarray
    move_mm: np.ndarray


def frame_pairs(frames: Sequence[CapturedFrame]) -> list[FramePair]:
    """Every group's base frame with each of its moved frames (at the reported positions)."""
    groups: dict[int, tuple[list[CapturedFrame], list[CapturedFrame]]] = {}
    for frame in frames:
        bases, moves = groups.setdefault(frame.group, ([], []))
        (bases if frame.role == "base" else moves).append(frame)
    pairs = []
    for group, (bases, moves) in sorted(groups.items()):
        if len(bases) == 1:
            base_mm = np.asarray(bases[0].stage_position_mm, float)
            pairs += [FramePair(group, bases[0], m, base_mm, np.asarray(m.stage_position_mm, float) - base_mm) for m in moves]
    return pairs


def match_session(
    pairs: Sequence[FramePair], camera: CameraModel, stage_to_camera: np.ndarray, geometry: StageGeometry, threads: int = 2
) -> PointPairs:
    """The points matched in every frame pair (``match_pair``), a group at a time on each of
    ``threads`` (its base frame's features found once)."""
    by_group: dict[int, list[int]] = {}
    for index, pair in enumerate(pairs):
        by_group.setdefault(pair.group, []).append(index)

    def matched(indices: list[int]) -> PointPairs:
        base_gray = to_gray8(pairs[indices[0]].base.image)
        base_features = _sift(base_gray)
        found = []
        for index in indices:
            pair = pairs[index]
            translation = stage_to_camera @ geometry.true_displacements(pair.move_mm)
            base_px, moved_px = match_pair(base_gray, to_gray8(pair.moved.image), camera, translation, base_features)
            found.append(_pairs(index, pair, base_px, moved_px))
        return PointPairs.concatenate(found)

    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="validation") as pool:
        return PointPairs.concatenate(list(pool.map(matched, by_group.values())))


def _pairs(index: int, pair: FramePair, base_px: np.ndarray, moved_px: np.ndarray) -> PointPairs:
    count = len(base_px)
    return PointPairs(
        np.full(count, pair.group),
        np.full(count, index),
        base_px,
        moved_px,
        np.tile(pair.base_mm, (count, 1)),
        np.tile(pair.move_mm, (count, 1)),
    )


def _through_plane(camera: CameraModel, rays: np.ndarray, normal: np.ndarray, offset: float, translation: np.ndarray) -> np.ndarray:
    """(..., 2) moved pixels of base rays (..., 2) that hit the plane n . X + offset = 0 (base
    camera's axes), NaN where the ray misses it in front of both views."""
    homogeneous = np.concatenate([rays, np.ones((*rays.shape[:-1], 1))], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        along = -offset / (homogeneous @ normal)
    moved = along[..., None] * homogeneous - translation
    in_front = (along > 0) & (moved[..., 2] > 0)
    moved[~in_front] = np.nan
    return camera.project(moved)


def refine_on_planes(
    pairs: Sequence[FramePair],
    matched: PointPairs,
    labels: np.ndarray,
    planes: Sequence[tuple[np.ndarray, float]],
    camera: CameraModel,
    stage_to_camera: np.ndarray,
    geometry: StageGeometry,
    threads: int = 2,
) -> tuple[PointPairs, np.ndarray]:
    """The matched points of each plane tracked again through the motion that plane makes:
    the moved frame resampled onto the base frame's pixels through the plane (lens included),
    so that Lucas-Kanade measures only the small residual of the model. A slanted plane looks
    different from the two viewpoints; tracked directly, the window's change of shape biases
    the disparity (by 2e-4 of it at 45 degrees, measured), and the depth with it. Returns
    (the retracked points, their labels)."""
    width, height = camera.image_size
    # The warp is smooth: computed every WARP_PITCH_PX pixels and interpolated (0.15 s -> 5 ms
    # a plane and frame at 1024^2; a projective map's curvature over 8 px is under 1e-3 px).
    columns = np.arange(0, width + WARP_PITCH_PX, WARP_PITCH_PX, dtype=float)
    rows = np.arange(0, height + WARP_PITCH_PX, WARP_PITCH_PX, dtype=float)
    rays = camera.rays(np.stack(np.meshgrid(columns, rows), axis=-1))
    upsample_x, upsample_y = np.meshgrid(
        np.arange(width, dtype=np.float32) / WARP_PITCH_PX, np.arange(height, dtype=np.float32) / WARP_PITCH_PX
    )

    def retracked(index: int) -> tuple[PointPairs, np.ndarray]:
        pair = pairs[index]
        base_gray, moved_gray = to_gray8(pair.base.image), to_gray8(pair.moved.image)
        base_position = geometry.true_displacements(pair.base_mm)
        translation = stage_to_camera @ geometry.true_displacements(pair.move_mm)
        parts, part_labels = [], []
        for label, (normal, offset) in enumerate(planes):
            chosen = (matched.pair == index) & (labels == label)
            if chosen.sum() < 8:
                continue
            normal_camera = stage_to_camera @ normal
            offset_camera = float(normal @ base_position + offset)
            coarse = _through_plane(camera, rays, normal_camera, offset_camera, translation).astype(np.float32)
            warp = [cv2.remap(np.ascontiguousarray(coarse[..., k]), upsample_x, upsample_y, cv2.INTER_LINEAR) for k in (0, 1)]
            for part in warp:
                part[~np.isfinite(part)] = -1.0
            warped = cv2.remap(moved_gray, warp[0], warp[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            start = matched.base_px[chosen].astype(np.float32).reshape(-1, 1, 2)
            forward, status, _ = cv2.calcOpticalFlowPyrLK(
                base_gray, warped, start, None, winSize=LK_WINDOW, maxLevel=0, criteria=LK_CRITERIA
            )
            backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
                warped, base_gray, forward, None, winSize=LK_WINDOW, maxLevel=0, criteria=LK_CRITERIA
            )
            residual = (forward - start).reshape(-1, 2).astype(float)
            good = (status.ravel() == 1) & (back_status.ravel() == 1)
            good &= (np.linalg.norm((backward - start).reshape(-1, 2), axis=1) < MAX_FB_PX) & (np.linalg.norm(residual, axis=1) < 1.0)
            base_px = matched.base_px[chosen][good]
            moved_px = _through_plane(camera, camera.rays(base_px + residual[good]), normal_camera, offset_camera, translation)
            finite = np.all(np.isfinite(moved_px), axis=1)
            parts.append(_pairs(index, pair, base_px[finite], moved_px[finite]))
            part_labels.append(np.full(int(finite.sum()), label))
        return PointPairs.concatenate(parts), (np.concatenate(part_labels) if part_labels else np.empty(0, int))

    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="validation") as pool:
        results = list(pool.map(retracked, range(len(pairs))))
    return PointPairs.concatenate([r[0] for r in results]), np.concatenate([r[1] for r in results]) if results else np.empty(0, int)


def triangulate(
    pairs: PointPairs, camera: CameraModel, stage_to_camera: np.ndarray, geometry: StageGeometry
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3) mm in the stage's axes, origin at the camera centre with the stage at
    zero; parallax (N,) pixels): each pair's ray midpoint, the baseline known."""
    base = np.column_stack([camera.rays(pairs.base_px), np.ones(len(pairs))])
    moved = np.column_stack([camera.rays(pairs.moved_px), np.ones(len(pairs))])
    translation = geometry.true_displacements(pairs.move_mm) @ stage_to_camera.T
    # lambda b - mu m = t, least squares per pair (the rays' closest points).
    bb, mm_, bm = np.sum(base * base, 1), np.sum(moved * moved, 1), np.sum(base * moved, 1)
    bt, mt = np.sum(base * translation, 1), np.sum(moved * translation, 1)
    determinant = bb * mm_ - bm * bm
    with np.errstate(invalid="ignore", divide="ignore"):
        along_base = (bt * mm_ - mt * bm) / determinant
        along_moved = (bt * bm - mt * bb) / determinant
    midpoint = 0.5 * (along_base[:, None] * base + (translation + along_moved[:, None] * moved))
    points = midpoint @ stage_to_camera + geometry.true_displacements(pairs.base_mm)
    ideal_moved = base * along_base[:, None] - translation
    with np.errstate(invalid="ignore", divide="ignore"):
        predicted_still = ideal_moved[:, :2] / ideal_moved[:, 2:3]
    parallax = np.linalg.norm(predicted_still - base[:, :2], axis=1) * camera.K[1, 1]
    parallax[~((along_base > 0) & (along_moved > 0))] = 0.0
    return points, parallax


def fit_plane(points: np.ndarray, viewpoint: np.ndarray) -> tuple[np.ndarray, float]:
    """(n, d): the plane n . x + d = 0 fitted by orthogonal regression, n a unit normal facing
    ``viewpoint``; d is then the origin's distance from the plane, positive on the side n faces."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
    if normal @ (viewpoint - centre) < 0:
        normal = -normal
    return normal, float(-normal @ centre)


def _ransac_plane(points: np.ndarray, threshold: float, rng: np.random.Generator) -> np.ndarray:
    """The inlier mask of the plane through three of the points with the most points within
    ``threshold``."""
    best = np.zeros(len(points), bool)
    for _ in range(RANSAC_ITERATIONS):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal)
        if length < 1e-9:
            continue
        inliers = np.abs((points - a) @ (normal / length)) < threshold
        if inliers.sum() > best.sum():
            best = inliers
    return best


def find_planes(points: np.ndarray, viewpoint: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N,) plane label of each point (0 the plane with the most points, -1 none): planes by
    RANSAC one after another, then each point given to its nearest plane (``settled``)."""
    rng = np.random.default_rng(seed)
    depth = float(np.median(np.linalg.norm(points - viewpoint, axis=1)))
    threshold = 0.01 * depth  # wide enough for the noise of a depth from a 100 mm baseline
    remaining = np.arange(len(points))
    planes: list[tuple[np.ndarray, float]] = []
    while len(planes) < MAX_PLANES and len(remaining) >= MIN_PLANE_POINTS:
        inliers = _ransac_plane(points[remaining], threshold, rng)
        if inliers.sum() < max(MIN_PLANE_POINTS, PLANE_SHARE * len(points)):
            break
        planes.append(fit_plane(points[remaining[inliers]], viewpoint))
        remaining = remaining[~inliers]
    labels = np.full(len(points), -1)
    for _ in range(3):
        if not planes:
            break
        labels = np.argmin(np.abs(np.column_stack([points @ n + d for n, d in planes])), axis=1)
        labels = settled(points, labels, len(planes), viewpoint)
        planes = [fit_plane(points[labels == i], viewpoint) if np.sum(labels == i) >= 3 else planes[i] for i in range(len(planes))]
    counts = [int((labels == i).sum()) for i in range(len(planes))]
    relabelled = np.full(len(points), -1)
    for new, old in enumerate(np.argsort(counts)[::-1]):
        if counts[old] >= MIN_PLANE_POINTS:
            relabelled[labels == old] = new
    return relabelled


def settled(points: np.ndarray, labels: np.ndarray, plane_count: int, viewpoint: np.ndarray) -> np.ndarray:
    """``labels`` without the points further from their plane than ROBUST_SIGMAS robust sigma
    (labelled -1), each plane fitted to its points again after each of two rounds."""
    labels = labels.copy()
    for _ in range(2):
        for index in range(plane_count):
            mine = labels == index
            if mine.sum() < 3:
                continue
            normal, offset = fit_plane(points[mine], viewpoint)
            distance = np.abs(points @ normal + offset)
            spread = 1.4826 * float(np.median(distance[mine]))
            labels[mine & (distance > max(ROBUST_SIGMAS * spread, 1e-9))] = -1
    return labels


@dataclass(frozen=True)
class Quantity:
    """A measured value with its 1-sigma: ``std_statistical`` (the groups' spread),
    ``std_calibration`` (the calibration's and the stage's uncertainty) and their total."""

    value: float
    std_statistical: float
    std_calibration: float
    per_group: tuple[float, ...] = ()

    @property
    def std_total(self) -> float:
        return float(np.hypot(self.std_statistical, self.std_calibration))


@dataclass(frozen=True)
class MeasuredPlane:
    normal: np.ndarray  # unit, stage axes, facing the camera
    distance_mm: Quantity  # from the camera centre with the stage at zero
    points: int
    groups: int
    rms_mm: float  # the points' distances from it


@dataclass(frozen=True)
class Reconstruction:
    """What ``validate`` measured: the planes (largest first) and the angle between every two
    of them (degrees, between their normals, both facing the camera: 90 for perpendicular
    walls, 0 for parallel planes), keyed by the planes' indices."""

    planes: list[MeasuredPlane]
    angles_deg: dict[tuple[int, int], Quantity]
    points: np.ndarray = field(repr=False)
    labels: np.ndarray = field(repr=False)
    pairs: int = 0
    messages: list[str] = field(default_factory=list)


def _measurements(points: np.ndarray, labels: np.ndarray, plane_count: int, viewpoint: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
    fits = [fit_plane(points[labels == i], viewpoint) for i in range(plane_count)]
    return [n for n, _ in fits], [d for _, d in fits]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def _camera_draws(camera: CameraModel, count: int, rng: np.random.Generator) -> list[CameraModel]:
    """Cameras drawn from ``camera``'s covariance (its ``parameter_names``: the intrinsics,
    then lens coefficients by OpenCV's names)."""
    if camera.covariance is None:
        return []
    names = list(camera.parameter_names)
    mean = np.array([_parameter(camera, name) for name in names])
    draws = rng.multivariate_normal(mean, np.asarray(camera.covariance, float), size=count, method="eigh")
    cameras = []
    for values in draws:
        named = dict(zip(names, values, strict=True))
        K = camera.K.copy()
        K[0, 0], K[1, 1] = named.get("fu", K[0, 0]), named.get("fv", K[1, 1])
        K[0, 1], K[0, 2], K[1, 2] = named.get("skew", K[0, 1]), named.get("u0", K[0, 2]), named.get("v0", K[1, 2])
        distortion = np.array(camera.distortion, float)
        for index, name in enumerate(camera.coefficient_names):
            distortion[index] = named.get(name, distortion[index])
        cameras.append(CameraModel(K, distortion, camera.image_size, lens_model=camera.lens_model))
    return cameras


def _parameter(camera: CameraModel, name: str) -> float:
    by_name = {"fu": camera.K[0, 0], "fv": camera.K[1, 1], "skew": camera.K[0, 1], "u0": camera.K[0, 2], "v0": camera.K[1, 2]}
    if name in by_name:
        return float(by_name[name])
    names = camera.coefficient_names
    return float(camera.distortion[names.index(name)]) if name in names else 0.0


def _geometry_draws(geometry: StageGeometry, sigma: np.ndarray, count: int, rng: np.random.Generator) -> list[StageGeometry]:
    """Axis maps drawn about ``geometry`` with the six numbers' 1-sigma ``sigma``
    (squareness XY XZ YZ in radians, scale X Y Z as fractions)."""
    if geometry.matrix is not None:
        base = np.zeros(6)  # a measured matrix: drawn as the ideal stage's numbers about it
        matrix = np.asarray(geometry.matrix, float)
    else:
        base, matrix = np.array([*geometry.squareness_rad, *geometry.scale_error]), np.eye(3)
    draws = []
    for numbers in base + rng.standard_normal((count, 6)) * sigma:
        drawn = StageGeometry(squareness_rad=(numbers[0], numbers[1], numbers[2]), scale_error=(numbers[3], numbers[4], numbers[5]))
        draws.append(StageGeometry(matrix=drawn.axis_map() @ matrix) if geometry.matrix is not None else drawn)
    return draws


def _resampled(
    points: np.ndarray, labels: np.ndarray, plane_count: int, viewpoint: np.ndarray, rng: np.random.Generator
) -> dict[str, list[float]]:
    """The planes' distances and angles over the points resampled with replacement."""
    values: dict[str, list[float]] = {}
    members = [np.flatnonzero(labels == i) for i in range(plane_count)]
    for _ in range(CALIBRATION_DRAWS):
        _record(values, {i: fit_plane(points[rng.choice(m, len(m))], viewpoint) for i, m in enumerate(members)})
    return values


def _record(values: dict[str, list[float]], fits: dict[int, tuple[np.ndarray, float]]) -> None:
    """Append to ``values`` what one reconstruction measured of the planes it fitted (by
    index): each plane's distance (``d<i>``) and the angle of every two (``a<j><i>``, j < i)."""
    for i, (normal, offset) in sorted(fits.items()):
        values.setdefault(f"d{i}", []).append(offset)
        for j in sorted(fits):
            if j < i:
                values.setdefault(f"a{j}{i}", []).append(_angle_deg(fits[j][0], normal))


def validate(
    frames: Sequence[CapturedFrame],
    camera: CameraModel,
    stage_to_camera: np.ndarray,
    geometry: StageGeometry | None = None,
    geometry_sigma: np.ndarray | None = None,
    seed: int = 0,
    threads: int = 2,
) -> Reconstruction:
    """Rebuild the scene of ``frames`` (stage positions as reported) with ``camera`` (its
    ``covariance`` the calibration's total, when known) and the calibration's
    ``stage_to_camera``; find its planes and measure them (see the module docstring).
    ``geometry`` is the stage's axis map the calibration used, ``geometry_sigma`` the six
    numbers' stated 1-sigma; the frames are matched on ``threads``. Raises ValidationError when nothing can be measured."""
    geometry = geometry or StageGeometry()
    stage_to_camera = np.asarray(stage_to_camera, float)
    frames_paired = frame_pairs(frames)
    matched = match_session(frames_paired, camera, stage_to_camera, geometry, threads)
    if len(matched) < MIN_PLANE_POINTS:
        raise ValidationError(f"only {len(matched)} points matched between the frames; the scene needs texture the moves keep in view")
    viewpoint = geometry.true_displacements(np.mean(matched.base_mm, axis=0))
    points, parallax = triangulate(matched, camera, stage_to_camera, geometry)
    usable = parallax >= MIN_PARALLAX_PX
    matched, points = matched.subset(usable), points[usable]
    labels = find_planes(points, viewpoint, seed) if len(points) >= MIN_PLANE_POINTS else np.full(len(points), -1)
    plane_count = int(labels.max()) + 1 if len(labels) else 0
    if plane_count == 0:
        raise ValidationError(f"no plane found among {len(points)} rebuilt points; validation needs planar surfaces in view (walls, a box)")
    pairs = matched
    for _ in range(RETRACKING_PASSES):
        planes = [fit_plane(points[labels == i], viewpoint) for i in range(plane_count)]
        pairs, labels = refine_on_planes(frames_paired, matched, labels, planes, camera, stage_to_camera, geometry, threads)
        points, parallax = triangulate(pairs, camera, stage_to_camera, geometry)
        usable = parallax >= MIN_PARALLAX_PX
        pairs, points = pairs.subset(usable), points[usable]
        labels = settled(points, labels[usable], plane_count, viewpoint)
        matched = pairs
    normals, offsets = _measurements(points, labels, plane_count, viewpoint)
    messages: list[str] = []
    # The spread over the groups: each group rebuilds the scene alone.
    group_values: dict[str, list[float]] = {}
    for group in np.unique(pairs.group):
        mine = [(pairs.group == group) & (labels == i) for i in range(plane_count)]
        _record(group_values, {i: fit_plane(points[m], viewpoint) for i, m in enumerate(mine) if m.sum() >= MIN_PLANE_POINTS // 3})
    # The calibration's and the stage's uncertainty, by drawing them.
    rng = np.random.default_rng(seed)
    cameras = _camera_draws(camera, CALIBRATION_DRAWS, rng)
    sigma = np.zeros(6) if geometry_sigma is None else np.asarray(geometry_sigma, float)
    geometries = _geometry_draws(geometry, sigma, max(len(cameras), CALIBRATION_DRAWS if np.any(sigma) else 0), rng)
    drawn: dict[str, list[float]] = {}
    for index in range(max(len(cameras), len(geometries))):
        drawn_camera = cameras[index] if cameras else camera
        drawn_geometry = geometries[index] if geometries else geometry
        drawn_points, _ = triangulate(pairs, drawn_camera, stage_to_camera, drawn_geometry)
        _record(drawn, {i: fit_plane(drawn_points[labels == i], viewpoint) for i in range(plane_count)})

    resampled: dict[str, list[float]] = {}

    def quantity(key: str, value: float) -> Quantity:
        per_group = group_values.get(key, [])
        if len(per_group) >= MIN_GROUPS:
            statistical = float(np.std(per_group, ddof=1) / np.sqrt(len(per_group)))
        else:  # too few groups for a spread: the points resampled, which misses the per-stop errors
            if not resampled:
                resampled.update(_resampled(points, labels, plane_count, viewpoint, rng))
            statistical = float(np.std(resampled[key], ddof=1))
        calibration = float(np.std(drawn[key], ddof=1)) if len(drawn.get(key, [])) >= 2 else 0.0
        return Quantity(value, statistical, calibration, tuple(per_group))

    measured = []
    for i in range(plane_count):
        mine = labels == i
        residual = points[mine] @ normals[i] + offsets[i]
        groups_seen = len(group_values.get(f"d{i}", []))
        if groups_seen < MIN_GROUPS:
            messages.append(
                f"plane {i + 1} is seen by {groups_seen} groups, too few for their spread: its statistical 1-sigma is its points'"
                " resampled, which leaves out the stage's per-stop errors"
            )
        measured.append(
            MeasuredPlane(normals[i], quantity(f"d{i}", offsets[i]), int(mine.sum()), groups_seen, float(np.sqrt(np.mean(residual**2))))
        )
    angles = {(j, i): quantity(f"a{j}{i}", _angle_deg(normals[j], normals[i])) for i in range(plane_count) for j in range(i)}
    return Reconstruction(measured, angles, points, labels, len(pairs), messages)
