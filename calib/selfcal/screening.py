"""Image checks that reject a frame before matching, each with a reason a person can act on."""

from __future__ import annotations

import cv2
import numpy as np

BLACK_PERCENTILE_LIMIT = 0.05
SATURATED_FRACTION_LIMIT = 0.02
FEATURELESS_STD_LIMIT = 0.01
BLUR_RATIO_LIMIT = 0.35


def full_scale(image: np.ndarray) -> float:
    return 65535.0 if image.dtype == np.uint16 else 255.0 if image.dtype == np.uint8 else float(np.max(image) or 1.0)


def sharpness(image: np.ndarray) -> float:
    """Mean squared Laplacian response over the variance of the image: detail per contrast,
    so that a dim frame is not mistaken for a blurred one. ``image`` is single-channel."""
    _, std = cv2.meanStdDev(image)
    variance = float(std[0, 0]) ** 2
    if variance == 0:
        return 0.0
    # An 8-bit frame's Laplacian fits 16 bits exactly; the statistics accumulate in float64
    # inside OpenCV, so no full-size float copy is made (three were 48 MiB a thread at 2048^2).
    depth = cv2.CV_16S if image.dtype == np.uint8 else cv2.CV_32F
    mean, std = cv2.meanStdDev(cv2.Laplacian(image, depth, ksize=3))
    return (float(mean[0, 0]) ** 2 + float(std[0, 0]) ** 2) / variance


def exposure_problem(image: np.ndarray) -> str | None:
    """Why a frame cannot be used on its own merits (black, saturated, featureless), or None."""
    scale = full_scale(image)
    values = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if values.dtype in (np.uint8, np.uint16):
        # A histogram for integer images: a sort of a 4-megapixel frame took most of the
        # screening's time, and comparisons made full-size temporaries.
        levels = 256 if values.dtype == np.uint8 else 65536
        histogram = cv2.calcHist([np.ascontiguousarray(values)], [0], None, [levels], [0, levels]).ravel()
        percentile_99 = float(np.searchsorted(np.cumsum(histogram), 0.99 * values.size))
        saturated = float(histogram[-1]) / values.size
    else:
        percentile_99 = float(np.percentile(values, 99))
        saturated = float(np.count_nonzero(values >= scale)) / values.size
    if percentile_99 < BLACK_PERCENTILE_LIMIT * scale:
        return "black (99% of pixels below 5% of full scale): check the lens cap, light and exposure"
    if saturated > SATURATED_FRACTION_LIMIT:
        return f"saturated ({100 * saturated:.1f}% of pixels at full scale): reduce exposure or gain"
    if float(cv2.meanStdDev(values)[1][0, 0]) < FEATURELESS_STD_LIMIT * scale:
        return "featureless (contrast under 1% of full scale): the camera sees no texture"
    return None


def blur_problem(frame_sharpness: float, reference_sharpness: float) -> str | None:
    """Why a frame is too blurred compared with the sequence's typical sharpness, or None."""
    if reference_sharpness > 0 and frame_sharpness < BLUR_RATIO_LIMIT * reference_sharpness:
        return (
            f"blurred (sharpness {frame_sharpness / reference_sharpness:.2f} of the sequence's median):"
            " check focus, and that the stage had settled before the grab"
        )
    return None


THUMBNAIL_SIDE_PX = 160
# Two views of a textured scene whose thumbnails correlate above this are the same view:
# measured on three of the demo's rendered sequences, a repeated view with fresh noise gives
# 0.99995, consecutive frames of a plan at most 0.35 (median 0.09).
STALE_SIMILARITY = 0.98
STALE_MIN_MOVE_MM = 1.0


def thumbnail(image: np.ndarray) -> np.ndarray:
    """The frame shrunk to THUMBNAIL_SIDE_PX, zero mean and unit variance."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    scale = THUMBNAIL_SIDE_PX / max(gray.shape)
    # Shrunk in the frame's own type: rounding an 8-bit thumbnail costs nothing measurable
    # against the similarity threshold, and a float copy of the frame was 16 MiB at 2048^2.
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32)
    return (small - small.mean()) / max(float(small.std()), 1e-12)


def thumbnail_similarity(first: np.ndarray, second: np.ndarray) -> float:
    """Normalised cross-correlation of two frames' thumbnails at zero shift: 1 for the same
    view (with fresh noise), much lower once the camera moved."""
    return float(np.mean(first * second))


def stale_problem(similarity: float, moved_mm: float, previous_name: str) -> str | None:
    """Why a frame that looks like the one before it, although the stage moved, is unusable."""
    if moved_mm >= STALE_MIN_MOVE_MM and similarity > STALE_SIMILARITY:
        return (
            f"shows no motion relative to {previous_name} although the stage moved {moved_mm:.1f} mm: a stale camera"
            " buffer (raise [camera] flush_frames) or a stage that did not move?"
        )
    return None
