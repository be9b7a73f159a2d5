"""Point tracks between a group's base frame and each moved frame.

Two stages, chosen by measurement on rendered frames (1024 x 1024, 1% read noise, a move
of (120, -80, 150) mm, transfer error against the true homography):

1. SIFT on copies shrunk to about 160 px (500 features), Lowe's ratio test, one-to-one
   matches and a MAGSAC homography: a coarse map, good to a pixel or two, which is all the
   second stage needs. After the first groups the map is usually predicted from the stage
   move instead (``calib.selfcal.prediction``), and SIFT runs only where that fails. (SIFT
   at full resolution is 0.2 px RMS with a 0.25 px offset, because OpenCV doubles the image
   for its first octave and halves keypoint coordinates without the half-pixel shift; it is
   also 0.4 s a frame. The copy's size trades time against margin:
   over 48 moved frames of the image benchmark's two cameras, the fewest coarse inliers were
   175 at 240 px, 128 at 160 px and 68 at 120 px, for 27, 16 and 8 ms a frame; the refined
   estimates were the same at all three, and on a 480 px copy with 1500 features they agreed
   within 0.05 sigma.)
2. Shi-Tomasi corners of the base frame tracked by pyramidal Lucas-Kanade into the moved
   frame warped back through the current homography, three times (the later passes remove
   the bias a coarse warp leaves; from the coarse map, two passes left the linear
   estimate's median errors up to 4x those of three, fv 0.038 against 0.009 px over ten seeds
   of the paper camera; the levels are ``TRACK_PYRAMID_LEVELS``): 0.03 px RMS, no
   measurable bias. From a predicted map the first pass is left out when the map is exact
   (an undistorted lens: within 0.2 px of the final homography) and searches deeper when a
   lens bends the image away from it (``calib.selfcal.sequence``).

Tracks keep every base corner with at least one good match: LK converged both ways
(forward-backward disagreement under ``max_fb_px``) and the final homography (MAGSAC,
loose threshold so lens distortion is not mistaken for outliers) agrees.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from calib.errors import CalibrationError
from calib.geometry.homography import fit_homography, transfer

COARSE_SIDE_PX = 160
RATIO = 0.75
LK_WINDOW = (21, 21)
# At most 20 iterations: a corner that converges needs a few from a start within a pixel, and
# the ones that ran to 50 were diverging, to be rejected by the forward-backward check anyway
# (measured: LK 16 -> 11 ms a call at one pyramid level, 800 corners; the refined estimates
# over ten paper-camera and six realistic-camera seeds the same to the printed digit).
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 1e-3)
# Pyramid levels (beyond the first) of ``track``'s Lucas-Kanade passes. Measured over ten
# seeds of the paper camera, the linear estimate's median errors fu fv skew u0 v0 (px):
# (2, 1, 1) 0.011 0.010 0.015 0.007 0.014; (1, 0, 0) 0.014 0.009 0.011 0.008 0.015 in 57% of
# the LK time; (1, 0) 0.019 0.038 0.014 0.016 0.033; (1, 0, 0) checking forward against
# backward only in the last pass, so that stray tracks reach the earlier homographies, 0.019
# 0.014 0.023 0.036 0.025. The refined estimates did not move in any of them (they come from
# the retracking). One level in the first pass covers the coarse map's error at the corners
# of a distorting lens.
TRACK_PYRAMID_LEVELS = (1, 0, 0)


def to_gray8(image: np.ndarray) -> np.ndarray:
    """Single-channel 8-bit copy for the detectors; 16-bit data is scaled, not clipped."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return (image >> 8).astype(np.uint8)
    return cv2.normalize(image.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def flattened(gray: np.ndarray, field: np.ndarray | None) -> np.ndarray:
    """The 8-bit frame divided by the sensor's brightness field (``calib.selfcal.flat_field``,
    mean 1, at the frame's size), so that a point moving across the sensor keeps its
    brightness, as Lucas-Kanade assumes; the frame itself without a field."""
    if field is None:
        return gray
    return np.clip(gray.astype(np.float32) / field + 0.5, 0, 255).astype(np.uint8)


# A moved frame's brightness is matched to its base frame's when its gain is further than this
# from 1: on a steady exposure the ratio comes out within 0.3 % of 1, and the frame is tracked
# as it is. (A gain and an offset fitted by least squares read 1.01-1.04 and -1 to -5 grey
# levels on a steady exposure: the resampled frame has less contrast than the base, as
# interpolation smooths it, which is no change of exposure.)
MATCHED_GAIN = 0.005
_BRIGHTNESS_SAMPLE_STEP = 3  # every third row and column: 1/9 of the pixels give one number


def matched_brightness(warped: np.ndarray, base_gray: np.ndarray) -> np.ndarray:
    """``warped`` (a moved frame resampled onto the base frame's pixels through the motion
    model, 8-bit) scaled so that its brightness matches the base frame's: Lucas-Kanade assumes
    brightness constancy, and a frame whose exposure changed (a lamp flickering on the mains,
    auto-exposure, a light switched on) breaks it over the whole frame. The warp has put the
    two pixel on pixel, so the gain is the ratio of their sums over every pixel both see
    unsaturated."""
    base = base_gray[::_BRIGHTNESS_SAMPLE_STEP, ::_BRIGHTNESS_SAMPLE_STEP]
    moved = warped[::_BRIGHTNESS_SAMPLE_STEP, ::_BRIGHTNESS_SAMPLE_STEP]
    usable = (moved > 2) & (moved < 253) & (base > 2) & (base < 253)
    if usable.sum() < 1000:
        return warped
    gain = float(np.sum(base[usable], dtype=np.float64) / np.sum(moved[usable], dtype=np.float64))
    if abs(gain - 1.0) <= MATCHED_GAIN:
        return warped
    matched = warped.astype(np.float32) * np.float32(gain) + np.float32(0.5)
    return np.clip(matched, 0, 255).astype(np.uint8)


# The scale (px, 1-sigma) of the local mean a frame is divided by before tracking through the
# model when the frames have a sensor field divided out: what the field's fit gets wrong is
# smooth at this scale, and the warped frame and its base show the same patch of the scene.
NORMALISING_SIGMA_PX = 8.0


def locally_normalised(gray: np.ndarray) -> np.ndarray:
    """The 8-bit frame divided by its own local mean (x 128): a brightness field smooth at
    ``NORMALISING_SIGMA_PX``, such as a vignetting the flat-field fit left, is gone from it,
    and a texture shifted by a fraction of a pixel stays shifted as much."""
    image = gray.astype(np.float32)
    local = cv2.GaussianBlur(image, (0, 0), NORMALISING_SIGMA_PX)
    return np.clip(128.0 * image / np.maximum(local, 4.0) + 0.5, 0, 255).astype(np.uint8)


PixelSource = Callable[[], np.ndarray]


@dataclass(frozen=True)
class FrameFeatures:
    """What one frame contributes: a way to read its pixels again and, when a coarse map is
    matched rather than predicted (``calib.selfcal.prediction``), its SIFT features, found on
    first use. The pixels are not held: a session's frames are read again when a tracking
    pass needs them (``rig.calibration``), so the decoded frames a calibration holds do not
    grow with their number."""

    pixels: PixelSource
    max_features: int = 500

    @property
    def gray(self) -> np.ndarray:
        return to_gray8(self.pixels())

    @functools.cached_property
    def sift(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(points in full-resolution pixels, descriptors, scale of the copy they came from)."""
        return sift_on_copy(self.gray, COARSE_SIDE_PX, self.max_features)


def sift_on_copy(gray: np.ndarray, side_px: int, max_features: int) -> tuple[np.ndarray, np.ndarray, float]:
    """SIFT on a copy of ``gray`` shrunk to ``side_px`` at most: (points in the frame's own
    pixels, descriptors (N, 128), the copy's scale)."""
    scale = min(1.0, side_px / max(gray.shape))
    small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    keypoints, descriptors = cv2.SIFT.create(nfeatures=max_features).detectAndCompute(small, None)
    if descriptors is None:
        return np.empty((0, 2)), np.empty((0, 128), np.float32), scale
    points = np.array([k.pt for k in keypoints], dtype=np.float64)
    # Pixel centres: small x_s = (x + 0.5) s - 0.5 for INTER_AREA shrinking.
    return (points + 0.5) / scale - 0.5, descriptors, scale


def ratio_matches(base_descriptors: np.ndarray, moved_descriptors: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """(base indices, moved indices) of the matches that pass Lowe's ratio test, one to one
    (a moved feature claimed twice keeps its closer base feature)."""
    best: dict[int, tuple[float, int]] = {}
    for pair in cv2.BFMatcher(cv2.NORM_L2).knnMatch(base_descriptors, moved_descriptors, k=2):
        if len(pair) < 2 or pair[0].distance >= ratio * pair[1].distance:
            continue
        first = pair[0]
        if first.trainIdx not in best or first.distance < best[first.trainIdx][0]:
            best[first.trainIdx] = (first.distance, first.queryIdx)
    moved_index = np.array(list(best), dtype=int)
    base_index = np.array([query for _, query in best.values()], dtype=int)
    return base_index, moved_index


def describe(image: np.ndarray | PixelSource, max_features: int = 500) -> FrameFeatures:
    """A frame's features (SIFT on a shrunk copy, up to ``max_features``, found when first
    needed); ``image`` is the frame's pixels or a callable that reads them."""
    pixels: PixelSource = image if callable(image) else functools.partial(_same, image)
    return FrameFeatures(pixels, max_features)


def _same(image: np.ndarray) -> np.ndarray:
    return image


def coarse_homography(base: FrameFeatures, moved: FrameFeatures) -> tuple[np.ndarray, int, int]:
    """(H, tentative matches, inliers) from SIFT ratio-test matches and MAGSAC.

    Raises CalibrationError when fewer than 4 matches survive.
    """
    (base_points, base_descriptors, base_scale), (moved_points, moved_descriptors, moved_scale) = base.sift, moved.sift
    if len(base_points) < 4 or len(moved_points) < 4:
        raise CalibrationError(f"too few features ({len(base_points)} and {len(moved_points)})")
    base_index, moved_index = ratio_matches(base_descriptors, moved_descriptors, RATIO)
    if len(base_index) < 4:
        raise CalibrationError(f"only {len(base_index)} features match between the frames")
    pixel_threshold = 1.5 / min(base_scale, moved_scale)
    fit = fit_homography(base_points[base_index], moved_points[moved_index], robust=True, inlier_threshold_px=pixel_threshold)
    return fit.H, len(base_index), fit.inlier_count


# goodFeaturesToTrack holds about 24 bytes a pixel while it searches (96 MiB at 2048^2, on
# each tracking thread), so a larger frame is searched in tiles of at most this side, each
# for its share of the corners.
CORNER_TILE_PX = 1024


def base_corners(base: FrameFeatures, max_corners: int = 800, min_distance_px: float = 12.0) -> np.ndarray:
    """(N, 2) well-spread Shi-Tomasi corners of a base frame: the track anchors."""
    gray = base.gray
    height, width = gray.shape
    row_edges = np.linspace(0, height, -(-height // CORNER_TILE_PX) + 1).round().astype(int)
    column_edges = np.linspace(0, width, -(-width // CORNER_TILE_PX) + 1).round().astype(int)
    found = []
    for top, bottom in itertools.pairwise(row_edges):
        for left, right in itertools.pairwise(column_edges):
            share = max(1, round(max_corners * (bottom - top) * (right - left) / (height * width)))
            corners = cv2.goodFeaturesToTrack(gray[top:bottom, left:right], share, 0.01, min_distance_px, blockSize=7)
            if corners is not None:
                found.append(corners.reshape(-1, 2).astype(np.float64) + np.array([left, top]))
    if not found:
        return np.empty((0, 2))
    points = np.concatenate(found)
    return points if len(found) == 1 else _spaced(points, min_distance_px)


def _spaced(points: np.ndarray, min_distance_px: float) -> np.ndarray:
    """The points in order, without any closer than ``min_distance_px`` to an earlier kept
    one (the tiles' corners are spaced within each tile, not across its edges)."""
    close = np.linalg.norm(points[:, None] - points[None], axis=2) < min_distance_px
    kept = np.ones(len(points), bool)
    for index in range(len(points)):
        if kept[index]:
            kept[index + 1 :] &= ~close[index, index + 1 :]
    return points[kept]


@dataclass(frozen=True)
class FrameTracks:
    """Where the base corners are in one moved frame (NaN where not tracked), with the
    homography fitted to them and the statistics a report needs (the SIFT counts are 0 when
    the coarse map was predicted)."""

    moved_points: np.ndarray
    homography: np.ndarray
    tentative_matches: int
    coarse_inliers: int
    tracked: int
    rms_px: float
    static: int = 0  # tracks that stayed where they were on the sensor while the scene moved


# A track is static when it moved under this (pixels) while its frame's homography moves it
# by more than STATIC_EXPECTED_PX: dust, a hot pixel or a mark on the window, fixed to the
# sensor, not to the scene.
STATIC_PX = 0.5
STATIC_EXPECTED_PX = 3.0


def count_static(corners: np.ndarray, moved_points: np.ndarray, H: np.ndarray) -> int:
    """How many of the tracks stayed put on the sensor where the homography moves the scene."""
    seen = np.all(np.isfinite(moved_points), axis=1)
    stayed = np.linalg.norm(moved_points[seen] - corners[seen], axis=1) < STATIC_PX
    expected = np.linalg.norm(transfer(H, corners[seen]) - corners[seen], axis=1) > STATIC_EXPECTED_PX
    return int(np.sum(stayed & expected))


def track(
    base: FrameFeatures,
    moved: FrameFeatures,
    corners: np.ndarray,
    max_fb_px: float = 0.1,
    outlier_px: float = 3.0,
    coarse: np.ndarray | None = None,
    levels: tuple[int, ...] = TRACK_PYRAMID_LEVELS,
) -> FrameTracks:
    """Track the base ``corners`` into the moved frame (see the module's two stages), from
    the ``coarse`` homography when one is given instead of the SIFT one; ``levels`` are the
    pyramid levels of the Lucas-Kanade passes."""
    H, tentative, coarse_inliers = (coarse, 0, 0) if coarse is not None else coarse_homography(base, moved)
    base_gray, moved_gray = base.gray, moved.gray
    height, width = base_gray.shape
    start = corners.astype(np.float32).reshape(-1, 1, 2)
    for level in levels:
        warped = cv2.warpPerspective(moved_gray, H, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        forward, status, _ = cv2.calcOpticalFlowPyrLK(
            base_gray, warped, start, None, winSize=LK_WINDOW, maxLevel=level, criteria=LK_CRITERIA
        )
        backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
            warped, base_gray, forward, None, winSize=LK_WINDOW, maxLevel=level, criteria=LK_CRITERIA
        )
        disagreement = np.linalg.norm((backward - start).reshape(-1, 2), axis=1)
        good = (status.ravel() == 1) & (back_status.ravel() == 1) & (disagreement < max_fb_px)
        if good.sum() < 4:
            raise CalibrationError(f"only {int(good.sum())} corners could be tracked")
        moved_points = np.full((len(corners), 2), np.nan)
        moved_points[good] = transfer(H, forward.reshape(-1, 2)[good].astype(np.float64))
        fit = fit_homography(corners[good], moved_points[good], robust=True, inlier_threshold_px=outlier_px)
        H = fit.H
    static = count_static(corners, moved_points, H)
    rejected = np.flatnonzero(good)[~fit.inliers]
    moved_points[rejected] = np.nan
    return FrameTracks(moved_points, H, tentative, coarse_inliers, int(fit.inlier_count), fit.rms_px, static)


def track_through_map(
    base: FrameFeatures,
    corners: np.ndarray,
    warped: np.ndarray,
    predict: Callable[[np.ndarray], np.ndarray],
    max_fb_px: float = 0.1,
    max_residual_px: float = 1.0,
    step: float = 1.0,
    checked: np.ndarray | None = None,
    field: np.ndarray | None = None,
) -> np.ndarray:
    """Re-track base ``corners`` through a dense model of the motion.

    ``warped`` is the moved frame resampled through the model onto the base frame's pixels
    (lens distortion included, which no homography can), and ``predict`` maps (N, 2) base
    pixels to where the model puts them in the moved frame. Where the model is right the
    warped frame looks like the base frame, so Lucas-Kanade only measures the model's small
    residual, without the bias a residual warp leaves. ``step`` is the share of that residual
    taken (``calib.selfcal.sequence`` takes less than all of it in its first pass).
    ``checked`` (N,) marks corners that passed the forward-backward check through a model
    that differs from this one by a small share of a pixel: only those are tracked, forward
    only, since the check measures the texture around a corner rather than the model (see
    ``calib.selfcal.sequence``). ``field``: the sensor's brightness field to divide the base
    frame by (``flattened``; ``warped`` is divided by it already). Returns (N, 2) moved pixels,
    NaN where tracking failed or the residual exceeds ``max_residual_px``.
    """
    base_gray = flattened(base.gray, field)
    warped = matched_brightness(warped, base_gray)
    if field is not None:
        base_gray, warped = locally_normalised(base_gray), locally_normalised(warped)
    chosen = np.arange(len(corners)) if checked is None else np.flatnonzero(checked)
    start = corners[chosen].astype(np.float32).reshape(-1, 1, 2)
    moved_points = np.full((len(corners), 2), np.nan)
    if len(chosen) == 0:
        return moved_points
    forward, status, _ = cv2.calcOpticalFlowPyrLK(base_gray, warped, start, None, winSize=LK_WINDOW, maxLevel=0, criteria=LK_CRITERIA)
    residual = (forward - start).reshape(-1, 2).astype(np.float64)
    good = (status.ravel() == 1) & (np.linalg.norm(residual, axis=1) < max_residual_px)
    if checked is None:
        backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
            warped, base_gray, forward, None, winSize=LK_WINDOW, maxLevel=0, criteria=LK_CRITERIA
        )
        disagreement = np.linalg.norm((backward - start).reshape(-1, 2), axis=1)
        good &= (back_status.ravel() == 1) & (disagreement < max_fb_px)
    kept = chosen[good]
    moved_points[kept] = predict(corners[kept] + step * residual[good])
    return moved_points
