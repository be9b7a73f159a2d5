"""Wand markers in IR-style frames: bright blobs -> sub-pixel centroids -> labels A, B, C."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import cv2
import numpy as np


@dataclass(frozen=True)
class MarkerSettings:
    threshold_fraction: float = 0.4  # of the range between background and the brightest pixel
    min_area_px: int = 4
    max_area_px: int = 2000
    min_fill: float = 0.55  # blob area over the area of its bounding circle: round blobs only
    collinearity_px: float = 1.5  # B's distance from the line AC, plus 1% of |AC|
    ratio_range: tuple[float, float] = (1.4, 2.8)  # AB / BC (about 2)


def detect_blobs(image: np.ndarray, settings: MarkerSettings = MarkerSettings()) -> np.ndarray:
    """(K, 2) intensity-weighted centroids of the round bright blobs of an 8/16-bit frame."""
    values = image.astype(np.float64)
    background = float(np.median(values))
    peak = float(values.max())
    if peak - background < 10 * max(values.std() * 0.05, 1e-9):
        return np.empty((0, 2))
    mask = (values > background + settings.threshold_fraction * (peak - background)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    centres = []
    for label in range(1, count):
        x, y, w, h, area = stats[label]
        if not settings.min_area_px <= area <= settings.max_area_px:
            continue
        radius = max(w, h) / 2.0
        if area / (np.pi * radius * radius) < settings.min_fill:
            continue
        # Weights over a margin around the blob, background removed, so faint edges count.
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        x1, y1 = min(x + w + 2, image.shape[1]), min(y + h + 2, image.shape[0])
        patch = np.clip(values[y0:y1, x0:x1] - background, 0.0, None)
        other = (labels[y0:y1, x0:x1] != 0) & (labels[y0:y1, x0:x1] != label)
        patch[other] = 0.0
        ys, xs = np.mgrid[y0:y1, x0:x1]
        total = patch.sum()
        centres.append([float((patch * xs).sum() / total), float((patch * ys).sum() / total)])
    return np.array(centres).reshape(-1, 2)


def label_markers(blobs: np.ndarray, settings: MarkerSettings = MarkerSettings()) -> tuple[np.ndarray | None, str | None]:
    """(3, 2) pixels of A, B, C, or (None, reason). A is the end farther from the middle
    marker B (AB is about 2 BC); exactly one collinear triple must fit."""
    if len(blobs) < 3:
        return None, f"missing marker ({len(blobs)} of 3 seen)"
    fits = []
    for a, b, c in permutations(range(len(blobs)), 3):
        if a > c:
            continue
        A, B, C = blobs[a], blobs[b], blobs[c]
        axis = C - A
        length = np.linalg.norm(axis)
        if length == 0:
            continue
        offset = abs(axis[0] * (B - A)[1] - axis[1] * (B - A)[0]) / length
        along = (B - A) @ axis / length**2
        if offset > settings.collinearity_px + 0.01 * length or not 0.0 < along < 1.0:
            continue
        ab, bc = np.linalg.norm(B - A), np.linalg.norm(C - B)
        low, high = settings.ratio_range
        if low <= ab / bc <= high:
            fits.append(np.array([A, B, C]))
        elif low <= bc / ab <= high:
            fits.append(np.array([C, B, A]))
    if len(fits) == 1:
        return fits[0], None
    if not fits:
        return None, "no collinear triple with AB:BC near 2" if len(blobs) == 3 else f"{len(blobs)} blobs and no wand among them"
    return None, f"ambiguous: {len(fits)} collinear triples among {len(blobs)} blobs"
