"""The brightness field fixed to the sensor (vignetting), measured from the tracks themselves.

A scene point tracked from a group's base frame into a moved frame is seen at two places on
the sensor; its albedo is the same in both, so the ratio of its brightness there is the ratio
of the sensor's field at the two places, times the moved frame's exposure against the base
frame's. Every track of every frame gives one such ratio: log V(moved) - log V(base) + log g
(frame) = log(I moved / I base), with log V smooth (even powers of the radius from the image
centre and a quadratic in x and y) and one gain g per moved frame. A least-squares fit over all of them, with a second fit after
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

# log V is even powers of the radius from the image centre and a quadratic in x and y. A
# lens's natural falloff (cos^4) and a mechanical roll-off (the barrel cutting the corners'
# cone) are radial; the roll-off bends fast near the corners, where few tracks are. Measured
# under cos^4 at half strength and a 25 % roll-off (47 % darker in the corners;
# benchmarks/real_optics.py's six seeds): a degree-4 polynomial in x and y left the
# intrinsics' median |error| at 1.32 statistical sigma, degree 6 at 0.95 but reading 63 % in
# the corners, this model 0.89 reading 48-61 %; on frames without vignetting it reads 4-15 %.
RADIAL_POWERS = 4  # r^2 (in the quadratic) .. r^8
# The brightness a track is compared by: the frame's local mean at this scale (pixels,
# 1-sigma). At 3 px the fit found a field of 11-16 % on frames rendered without any (the
# texture's own local mean changes with its scale as the stage moves in depth); at 10 px, 6-11 %.
SAMPLING_SIGMA_PX = 10.0
_SAMPLING_SHRINK = 4  # the local mean is found on a copy this many times smaller
# A field is divided out when its darkest point is below this share of its brightest: above
# it, the field measured on frames rendered without vignetting (4-15 %) could be the fit's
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
    covered: np.ndarray | None = None  # (rows, columns) where tracks were seen; None: everywhere

    @property
    def darkest_share(self) -> float:
        """The field's darkest point over its brightest, where the tracks were: beyond them a
        fit is an extrapolation."""
        values = self.field if self.covered is None or not self.covered.any() else self.field[self.covered]
        return float(values.min() / values.max())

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
    """log V's terms at ``points``, all but the constant (which the gains hold): even powers
    of the radius from the image centre up to r^8 (a lens's falloff and its barrel's roll-off
    are radial about the optical axis) and a quadratic in x and y (a centre off the image's,
    a tilted sensor)."""
    u = (2.0 * points[:, 0] + 1.0) / width - 1.0
    v = (2.0 * points[:, 1] + 1.0) / height - 1.0
    r2 = (u * u + v * v) / 2.0  # 1 at the corners
    return np.stack([u, v, u * u, u * v, v * v, *(r2**k for k in range(2, RADIAL_POWERS + 1))], axis=1)


def measure_sensor_field(groups: Sequence[TrackedGroup], image_size: tuple[int, int]) -> SensorField | None:
    """The sensor's field from the tracks of ``groups`` (``image_size`` (width, height)); None
    when too few tracks are bright enough to compare."""
    width, height = image_size
    rows, ratios, frames, seen_at = [], [], [], []
    frame = 0
    for group in groups:
        base_values = _local_means(to_gray8(group.base_pixels()), group.base_points)
        base_terms = _terms(group.base_points, width, height)
        for pixels, moved in zip(group.moved_pixels, group.moved_points, strict=True):
            seen = np.flatnonzero(np.all(np.isfinite(moved), axis=1))
            moved_values = _local_means(to_gray8(pixels()), moved[seen])
            bright = (moved_values > 5.0) & (base_values[seen] > 5.0)  # far from black, where the ratio is noise
            kept = seen[bright]
            seen_at += [moved[kept], group.base_points[kept]]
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
    gains = np.exp(solution[design.shape[1] :])
    return SensorField(
        np.asarray(field / field.mean(), np.float32), gains, int(kept.sum()), _covered(np.concatenate(seen_at), rows_at.shape)
    )


def _covered(points: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(rows, columns) of the field's grid: the cells within two cells of a tracked point."""
    cells = np.zeros(shape, np.uint8)
    at = np.clip((points // _GRID_STEP_PX).astype(int), 0, [shape[1] - 1, shape[0] - 1])
    cells[at[:, 1], at[:, 0]] = 1
    return cv2.dilate(cells, np.ones((5, 5), np.uint8)).astype(bool)
