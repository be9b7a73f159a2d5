"""The brightness field fixed to the sensor (vignetting), measured from the tracks themselves.

A scene point tracked from a group's base frame into a moved frame is seen at two places on
the sensor; its albedo is the same in both, so the ratio of its brightness there is the ratio
of the sensor's field at the two places, times the moved frame's exposure against the base
frame's. Every track of every frame gives one such ratio: log V(moved) - log V(base) + log g
(frame) = log(I moved / I base), with log V a smooth polynomial in the image coordinates and
one gain g per moved frame. A least-squares fit over all of them, with a second fit after
dropping the worst residuals (a point in a specular patch, a shadow), gives V without a
flat-field target and whatever the scene looks like.

Why it matters: Lucas-Kanade assumes brightness constancy, and a texture moving across a
field fixed to the sensor breaks it in a pattern centred on the optics. Measured on the
default world (1024^2, f = 1000) with cos^4 vignetting, 57 % darker in the corners, over six
seeds: the refinement's RMS 0.07-0.08 px against 0.013 px without vignetting, u0 up to
0.21 px off (3.6 sigma); tracked on frames divided by the field measured here, the RMS 0.014-
0.021 px and every intrinsic within 0.03 px of the truth (at most 2.4 sigma). The gains come
out within 1-3 % of 1 on the simulator's steady exposure.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from calib.selfcal.tracking import to_gray8

FIELD_DEGREE = 4  # of the polynomial in x and y that is log V
# The brightness a track is compared by: the frame's local mean at this scale (pixels,
# 1-sigma). At 3 px the fit found a field of 11-16 % on frames rendered without any (the
# texture's own local mean changes with its scale as the stage moves in depth); at 10 px, 6-11 %.
SAMPLING_SIGMA_PX = 10.0
_SAMPLING_SHRINK = 4  # the local mean is found on a copy this many times smaller
# A field is divided out when its darkest point is below this share of its brightest: above
# it, the field measured on frames rendered without vignetting (6-11 %) could be the fit's
# own error. Real lenses fall off by 20-60 % towards the corners.
APPLIED_BELOW = 0.8
_GRID_STEP_PX = 8  # the field is held at this pitch and resized to the frame where used


@dataclass(frozen=True)
class TrackedGroup:
    """What the fit reads of a group: its base frame's pixels and points, and per moved
    frame its pixels and where each base point was seen (NaN where not)."""

    base_pixels: Callable[[], np.ndarray]
    base_points: np.ndarray
    moved_pixels: Sequence[Callable[[], np.ndarray]]
    moved_points: np.ndarray


@dataclass(frozen=True)
class SensorField:
    """The measured field, mean 1, on a grid of ``_GRID_STEP_PX`` (rows, columns); the gain of
    every moved frame against its base frame; the tracks the fit kept."""

    field: np.ndarray
    gains: np.ndarray
    tracks_used: int

    @property
    def darkest_share(self) -> float:
        return float(self.field.min() / self.field.max())

    @property
    def applied(self) -> bool:
        return self.darkest_share < APPLIED_BELOW

    def at_size(self, width: int, height: int) -> np.ndarray:
        return cv2.resize(self.field, (width, height), interpolation=cv2.INTER_CUBIC)

    def message(self) -> str:
        if not self.applied:
            return (
                f"vignetting under {100 * (1 - APPLIED_BELOW):.0f} % (the tracks measure {100 * (1 - self.darkest_share):.0f} %"
                " at the darkest point): the frames were tracked as they are"
            )
        return (
            f"vignetting measured from the tracks: {100 * (1 - self.darkest_share):.0f} % darker at the darkest point of"
            " the frame; the frames were tracked with it divided out"
        )


def _local_means(gray: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The frame's local mean brightness at ``points`` (N, 2), on a shrunk copy."""
    # Shrunk in the frame's own type: a float copy of a 2048^2 frame is 16 MiB and most of the cost.
    shrunk = cv2.resize(gray, None, fx=1 / _SAMPLING_SHRINK, fy=1 / _SAMPLING_SHRINK, interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(shrunk.astype(np.float32), (0, 0), SAMPLING_SIGMA_PX / _SAMPLING_SHRINK)
    at = ((points + 0.5) / _SAMPLING_SHRINK - 0.5).astype(np.float32).reshape(-1, 1, 2)
    return cv2.remap(small, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()


def _terms(points: np.ndarray, width: int, height: int) -> np.ndarray:
    """The polynomial's terms at ``points``, all but the constant (which the gains hold)."""
    u = (2.0 * points[:, 0] + 1.0) / width - 1.0
    v = (2.0 * points[:, 1] + 1.0) / height - 1.0
    return np.stack([u**i * v**j for i in range(FIELD_DEGREE + 1) for j in range(FIELD_DEGREE + 1 - i) if i + j > 0], axis=1)


def measure_sensor_field(groups: Sequence[TrackedGroup], image_size: tuple[int, int]) -> SensorField | None:
    """The sensor's field from the tracks of ``groups`` (``image_size`` (width, height)); None
    when too few tracks are bright enough to compare."""
    width, height = image_size
    rows, ratios, frames = [], [], []
    frame = 0
    for group in groups:
        base_values = _local_means(to_gray8(group.base_pixels()), group.base_points)
        base_terms = _terms(group.base_points, width, height)
        for pixels, moved in zip(group.moved_pixels, group.moved_points, strict=True):
            seen = np.flatnonzero(np.all(np.isfinite(moved), axis=1))
            moved_values = _local_means(to_gray8(pixels()), moved[seen])
            bright = (moved_values > 5.0) & (base_values[seen] > 5.0)  # far from black, where the ratio is noise
            kept = seen[bright]
            rows.append(_terms(moved[kept], width, height) - base_terms[kept])
            ratios.append(np.log(moved_values[bright] / base_values[kept]))
            frames.append(np.full(len(kept), frame))
            frame += 1
    design = np.concatenate(rows) if rows else np.empty((0, 0))
    if len(design) < 10 * (design.shape[1] + frame):
        return None
    gain_columns = np.zeros((len(design), frame))
    gain_columns[np.arange(len(design)), np.concatenate(frames)] = 1.0
    system = np.concatenate([design, gain_columns], axis=1)
    right = np.concatenate(ratios)
    solution, *_ = np.linalg.lstsq(system, right, rcond=None)
    residual = right - system @ solution
    kept = np.abs(residual) < 3.0 * 1.4826 * np.median(np.abs(residual))
    solution, *_ = np.linalg.lstsq(system[kept], right[kept], rcond=None)
    rows_at, columns_at = np.mgrid[0:height:_GRID_STEP_PX, 0:width:_GRID_STEP_PX]
    grid = np.column_stack([columns_at.ravel(), rows_at.ravel()]).astype(float) + (_GRID_STEP_PX - 1) / 2
    field = np.exp(_terms(grid, width, height) @ solution[: design.shape[1]]).reshape(rows_at.shape)
    return SensorField(np.asarray(field / field.mean(), np.float32), np.exp(solution[design.shape[1] :]), int(kept.sum()))
