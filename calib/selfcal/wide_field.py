"""A fisheye's start: the equidistant lens that makes a translation's matches a homography.

The trackers' checks, the linear start and the refinement's seed assume a pinhole, under
which a stage translation maps the scene's plane by a homography. A lens past about 120
degrees bends that far beyond what they allow: a rendered 150-degree fisheye's frames fail
the translation check at 0.35-0.68 against 0.25, and a homography-guided tracker loses its
outer tracks. Such a lens's image radius grows about as the ray's angle from the axis
(r = f theta: the equidistant lens, OpenCV's fisheye with k1..k4 at zero), so the focal length
of the equidistant lens that makes SIFT matches of the first group's moves closest to
homographies is found by a search over the field of view (``find_seed_lens``), and the frames
are resampled to a pinhole's view through it (``SeedLens.view``). The tracking, checks,
linear start and seed run on those views as on any pinhole's frames; the tracks are carried
back to the frames' own pixels (``SeedLens.to_frame``) for the fisheye refinement and every
tracking pass after it.

The same search tells a fisheye from a lens OpenCV's model holds (``lens_model = "auto"``):
measured on rendered 1024x1024 frames, the matches of a 150-degree fisheye are closest to
homographies through an equidistant lens of 75 degrees from the axis to the corner (0.76 px
against a pinhole's 3.39 px); a wide lens's (k1 -0.28, f = 1000) through one of 40 degrees; a
narrow lens's through none better than the pinhole.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from calib.camera import camera_matrix, distort_fisheye
from calib.errors import CalibrationError
from calib.geometry.homography import fit_homography, transfer
from calib.selfcal import tracking

# The searched half-angles (degrees) from the axis to the image's corner, in SEARCH_STEP_DEG
# steps, then refined between the best step's neighbours.
SEARCH_FROM_DEG, SEARCH_TO_DEG, SEARCH_STEP_DEG = 20.0, 95.0, 5.0
# Matches beyond this angle from the axis are left out of a trial: a pinhole's view has
# none at 90 degrees.
LARGEST_MATCH_ANGLE_DEG = 85.0
# A lens is started as a fisheye when its best equidistant lens reaches this far to the
# corner (a diagonal field of 120 degrees) and fits the matches this much better than a
# pinhole does.
FISHEYE_FROM_DEG = 60.0
FISHEYE_BETTER_BY = 2.0
# The pinhole view reaches at most this far from the axis at its corners: its scale falls as
# cos^2 of the angle, so the edges of a wider view are stretched more than they are worth.
VIEW_HALF_ANGLE_DEG = 72.0
# A match a pinhole's homography misses by more than this share of the half-diagonal is wrong.
GROSS_MISMATCH_SHARE = 0.1
MIN_MATCHES = 20

PlaneMap = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class FieldSearch:
    """What the search found: the best equidistant lens's half-angle to the image's corner
    (degrees) and its focal length (px), the median transfer error (px) of the matches
    through it and through a pinhole's homography."""

    half_angle_deg: float
    focal_px: float
    equidistant_error_px: float
    pinhole_error_px: float

    @property
    def fisheye(self) -> bool:
        return self.half_angle_deg >= FISHEYE_FROM_DEG and self.equidistant_error_px * FISHEYE_BETTER_BY <= self.pinhole_error_px

    def words(self) -> str:
        return (
            f"a translation's matches are closest to homographies through an equidistant lens reaching"
            f" {self.half_angle_deg:.0f} degrees from the axis to the corner ({self.equidistant_error_px:.2f} px, a"
            f" pinhole {self.pinhole_error_px:.2f} px)"
        )


@dataclass(frozen=True)
class SeedLens:
    """The equidistant lens (principal point at the image's centre) and the pinhole view the
    frames are resampled to: ``frame_K`` maps the lens's normalised image to the frame's
    pixels, ``view_K`` the view's rays to its pixels; both images are ``image_size``;
    ``view_maps`` the remap tables from view pixels to frame pixels."""

    frame_K: np.ndarray
    view_K: np.ndarray
    image_size: tuple[int, int]
    search: FieldSearch
    view_maps: tuple[np.ndarray, np.ndarray] = field(repr=False, compare=False, default=(np.empty(0), np.empty(0)))

    def to_frame(self, view_pixels: np.ndarray) -> np.ndarray:
        """(..., 2) view pixels -> the frame's pixels (NaN stays NaN)."""
        points = np.asarray(view_pixels, float)
        rays = (points - self.view_K[:2, 2]) / np.diag(self.view_K)[:2]
        return distort_fisheye(rays, np.zeros(4)) * np.diag(self.frame_K)[:2] + self.frame_K[:2, 2]

    def view(self, image: np.ndarray) -> np.ndarray:
        """The frame resampled to the pinhole's view (black where the frame does not reach)."""
        return cv2.remap(image, *self.view_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def frame_intrinsics(self, view_K: np.ndarray) -> np.ndarray:
        """A K estimated in the view as the frame's K near the axis, where the view is the
        frame scaled by frame_K view_K^-1 (the equidistant lens bends nothing there)."""
        return self.frame_K @ np.linalg.inv(self.view_K) @ np.asarray(view_K, float)


def _matches(base: tracking.FrameFeatures, moved: Sequence[tracking.FrameFeatures], gross_px: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """SIFT matches from the base into each moved frame, less those a pinhole's homography
    misses by more than ``gross_px`` (wrong matches: no lens bends a translation that far)."""
    pairs = []
    base_points, base_descriptors, _ = base.sift
    for frame in moved:
        points, descriptors, _ = frame.sift
        if len(base_points) < 4 or len(points) < 4:
            continue
        base_index, moved_index = tracking.ratio_matches(base_descriptors, descriptors, tracking.RATIO)
        if len(base_index) < MIN_MATCHES:
            continue
        fit = fit_homography(base_points[base_index], points[moved_index], robust=True, inlier_threshold_px=gross_px)
        if fit.inlier_count >= MIN_MATCHES:
            pairs.append((base_points[base_index][fit.inliers], points[moved_index][fit.inliers]))
    return pairs


def _equidistant_rays(angles: np.ndarray) -> np.ndarray:
    """The rays (x / z, y / z) of an equidistant lens's normalised image points (theta_d = theta)."""
    theta = np.linalg.norm(angles, axis=1)
    scale = np.where(theta > 1e-12, np.tan(theta) / np.where(theta > 1e-12, theta, 1.0), 1.0)
    return angles * scale[:, None]


def _transfer_error(base: np.ndarray, moved: np.ndarray, to_plane: PlaneMap, from_plane: PlaneMap) -> float:
    """Median distance (px) between the moved matches and the base ones carried by the
    least-squares homography between their images under ``to_plane``."""
    rays_base, rays_moved = to_plane(base), to_plane(moved)
    fit = fit_homography(rays_base, rays_moved)
    return float(np.median(np.linalg.norm(from_plane(transfer(fit.H, rays_base)) - moved, axis=1)))


def _equidistant_error(pairs: list[tuple[np.ndarray, np.ndarray]], centre: np.ndarray, focal_px: float) -> float:
    largest = np.radians(LARGEST_MATCH_ANGLE_DEG)
    errors = []
    for base, moved in pairs:
        inside = (np.linalg.norm(base - centre, axis=1) < largest * focal_px) & (
            np.linalg.norm(moved - centre, axis=1) < largest * focal_px
        )
        if inside.sum() < MIN_MATCHES:
            return float("inf")
        errors.append(
            _transfer_error(
                base[inside],
                moved[inside],
                lambda pixels: _equidistant_rays((pixels - centre) / focal_px),
                lambda rays: distort_fisheye(rays, np.zeros(4)) * focal_px + centre,
            )
        )
    return float(np.mean(errors))


def _pinhole_error(pairs: list[tuple[np.ndarray, np.ndarray]]) -> float:
    return float(np.mean([_transfer_error(base, moved, lambda p: p, lambda p: p) for base, moved in pairs]))


def search_field(base: tracking.FrameFeatures, moved: Sequence[tracking.FrameFeatures], image_size: tuple[int, int]) -> FieldSearch:
    """The equidistant lens that makes the matches from ``base`` into each ``moved`` frame
    (one group's moves) closest to homographies. Raises CalibrationError with too few matches."""
    width, height = image_size
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    half_diagonal = float(np.hypot(width, height)) / 2
    pairs = _matches(base, moved, GROSS_MISMATCH_SHARE * half_diagonal)
    if not pairs:
        raise CalibrationError("too few SIFT matches between the first group's frames to measure the lens's field of view")

    def error(half_angle_deg: float) -> float:
        return _equidistant_error(pairs, centre, half_diagonal / np.radians(half_angle_deg))

    angles = np.arange(SEARCH_FROM_DEG, SEARCH_TO_DEG + 1e-9, SEARCH_STEP_DEG)
    errors = np.array([error(a) for a in angles])
    best = int(np.argmin(errors))
    angle, value = float(angles[best]), float(errors[best])
    if 0 < best < len(angles) - 1 and np.all(np.isfinite(errors[best - 1 : best + 2])):
        # The vertex of the parabola through the best step and its neighbours.
        before, at, after = errors[best - 1 : best + 2]
        curvature = before - 2 * at + after
        if curvature > 0:
            vertex = angle + 0.5 * SEARCH_STEP_DEG * (before - after) / curvature
            at_vertex = error(vertex)
            if at_vertex < value:
                angle, value = vertex, at_vertex
    return FieldSearch(angle, half_diagonal / np.radians(angle), value, _pinhole_error(pairs))


def seed_lens(search: FieldSearch, image_size: tuple[int, int]) -> SeedLens:
    """The equidistant lens the search found and the pinhole view of it that reaches the
    image's corner (at most VIEW_HALF_ANGLE_DEG from the axis)."""
    width, height = image_size
    centre_u, centre_v = (width - 1) / 2, (height - 1) / 2
    half_diagonal = float(np.hypot(width, height)) / 2
    view_focal = half_diagonal / np.tan(np.radians(min(search.half_angle_deg, VIEW_HALF_ANGLE_DEG)))
    frame_K = camera_matrix(search.focal_px, search.focal_px, 0.0, centre_u, centre_v)
    view_K = camera_matrix(view_focal, view_focal, 0.0, centre_u, centre_v)
    lens = SeedLens(frame_K, view_K, image_size, search)
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    frame = lens.to_frame(np.stack([u, v], axis=-1)).astype(np.float32)
    return dataclasses.replace(lens, view_maps=(np.ascontiguousarray(frame[..., 0]), np.ascontiguousarray(frame[..., 1])))
