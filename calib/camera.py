"""The camera model: the five-parameter pinhole of paper 000 (section 2.1) and THE lens models.

The lens models act on ideal normalised coordinates (x, y) = (X / Z, Y / Z), written here once
for the refinement, the wand's bundle adjustment and the simulators alike:

- ``opencv``: OpenCV's radial-tangential polynomial, coefficients (k1, k2, p1, p2[, k3]), with
  its rational denominator (k4, k5, k6: 8 coefficients) and thin-prism terms (s1..s4: 12),
  in OpenCV's order (``cv2.projectPoints`` takes the same array).
- ``fisheye``: Kannala-Brandt as OpenCV's fisheye module has it (k1..k4 on the angle from the
  axis, theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)), for lenses past
  about 120 degrees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

PARAMETER_NAMES = ("fu", "fv", "skew", "u0", "v0")


def camera_matrix(fu: float, fv: float, skew: float, u0: float, v0: float) -> np.ndarray:
    """K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]] as a (3, 3) array."""
    return np.array([[fu, skew, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def intrinsic_parameters(K: np.ndarray) -> np.ndarray:
    """(fu, fv, skew, u0, v0) of a (3, 3) upper-triangular K with K[2, 2] = 1."""
    return np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]])


@dataclass(frozen=True)
class Intrinsics:
    """Intrinsics as a camera matrix with the named parameters read from it."""

    K: np.ndarray

    @property
    def fu(self) -> float:
        return float(self.K[0, 0])

    @property
    def fv(self) -> float:
        return float(self.K[1, 1])

    @property
    def skew(self) -> float:
        return float(self.K[0, 1])

    @property
    def u0(self) -> float:
        return float(self.K[0, 2])

    @property
    def v0(self) -> float:
        return float(self.K[1, 2])

    def parameters(self) -> np.ndarray:
        """(5,) array in the order of ``PARAMETER_NAMES``."""
        return intrinsic_parameters(self.K)

    def as_dict(self) -> dict[str, float]:
        return dict(zip(PARAMETER_NAMES, (float(p) for p in self.parameters()), strict=True))


def _coefficients(distortion: Sequence[float] | np.ndarray | None) -> tuple[float, float, float, float, float]:
    values = [] if distortion is None else [float(c) for c in np.ravel(distortion)]
    if len(values) > 5:
        raise ValueError(f"the lens model takes up to 5 coefficients (k1, k2, p1, p2, k3), got {len(values)}")
    k1, k2, p1, p2, k3 = values + [0.0] * (5 - len(values))
    return k1, k2, p1, p2, k3


# How many coefficients the ``opencv`` lens model takes: k1 k2 p1 p2, k3, the rational k4-k6,
# the thin prism s1-s4 (OpenCV's 14, a tilted sensor, is not among them).
OPENCV_COEFFICIENT_COUNTS = (4, 5, 8, 12)
OPENCV_COEFFICIENT_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")
FISHEYE_COEFFICIENT_NAMES = ("k1", "k2", "k3", "k4")


def coefficient_names(lens_model: str) -> tuple[str, ...]:
    """The names of a lens model's coefficients, in its array's order."""
    return FISHEYE_COEFFICIENT_NAMES if lens_model == "fisheye" else OPENCV_COEFFICIENT_NAMES


LENS_MODELS = ("opencv", "fisheye")


def _opencv_coefficients(distortion: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """The coefficients padded to the next of OpenCV's lengths (5, 8 or 12)."""
    values = np.zeros(0) if distortion is None else np.asarray(distortion, float).ravel()
    if len(values) > 12:
        raise ValueError(f"the opencv lens model takes up to 12 coefficients (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4), got {len(values)}")
    length = next(n for n in (5, 8, 12) if n >= len(values))
    return np.concatenate([values, np.zeros(length - len(values))])


def _rational_and_prism(normalised: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """OpenCV's model with its rational denominator and thin-prism terms (12 coefficients)."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = np.concatenate([coefficients, np.zeros(12 - len(coefficients))])
    x, y = normalised[..., 0], normalised[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    return np.stack(
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4,
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4,
        ],
        axis=-1,
    )


def distort(normalised: np.ndarray, distortion: Sequence[float] | np.ndarray | None, lens_model: str = "opencv") -> np.ndarray:
    """(..., 2) ideal normalised coordinates -> (..., 2) distorted ones (OpenCV's model, or the
    fisheye with ``lens_model="fisheye"``)."""
    if lens_model == "fisheye":
        return distort_fisheye(normalised, np.zeros(4) if distortion is None else distortion)
    normalised = np.asarray(normalised, float)
    if distortion is not None and np.size(distortion) > 5:
        return _rational_and_prism(normalised, _opencv_coefficients(distortion))
    k1, k2, p1, p2, k3 = _coefficients(distortion)
    if not any((k1, k2, p1, p2, k3)):
        return normalised
    x, y = normalised[..., 0], normalised[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.stack(
        [x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y],
        axis=-1,
    )


def distortion_jacobian(
    normalised: np.ndarray, distortion: Sequence[float] | np.ndarray | None, lens_model: str = "opencv"
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2, 2) derivative of ``distort`` with respect to the ideal coordinates, and
    (N, 2, C) with respect to the coefficients, returned as (d_point, d_coefficients): C = 4
    (k1 k2 p1 p2) for up to four coefficients, else the coefficients' own count, 5 (k3), 6 (and
    the rational k4), 8 (and k5 k6) or 12 (and the thin prism's s1..s4), in OpenCV's order; the
    fisheye's k1..k4 (C = 4) with ``lens_model="fisheye"``."""
    if lens_model == "fisheye":
        return fisheye_jacobian(normalised, np.zeros(4) if distortion is None else distortion)
    values = np.zeros(4) if distortion is None else np.asarray(distortion, float).ravel()
    count = max(4, len(values))
    if count not in (4, 5, 6, 8, 12):
        raise ValueError(f"the lens model's derivatives are for 4, 5, 6, 8 or 12 of OpenCV's coefficients, got {len(values)}")
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = np.concatenate([values, np.zeros(12 - len(values))])
    normalised = np.asarray(normalised, float).reshape(-1, 2)
    x, y = normalised[:, 0], normalised[:, 1]
    r2 = x * x + y * y
    r4, r6 = r2 * r2, r2 * r2 * r2
    numerator = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    inverse_denominator = 1.0 / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    radial = numerator * inverse_denominator
    # d radial / d r2, times 2 (the quotient rule; the denominator is 1 without k4-k6)
    slope = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2) - radial * (k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2))) * inverse_denominator
    d_point = np.empty((len(x), 2, 2))
    d_point[:, 0, 0] = radial + slope * x * x + 2.0 * p1 * y + 6.0 * p2 * x
    d_point[:, 0, 1] = slope * x * y + 2.0 * p1 * x + 2.0 * p2 * y
    d_point[:, 1, 0] = d_point[:, 0, 1]
    d_point[:, 1, 1] = radial + slope * y * y + 6.0 * p1 * y + 2.0 * p2 * x
    if count == 12:  # the thin prism: s1 r^2 + s2 r^4 added to x, s3 r^2 + s4 r^4 to y
        along_x, along_y = s1 + 2.0 * s2 * r2, s3 + 2.0 * s4 * r2
        d_point[:, 0, 0] += 2.0 * x * along_x
        d_point[:, 0, 1] += 2.0 * y * along_x
        d_point[:, 1, 0] += 2.0 * x * along_y
        d_point[:, 1, 1] += 2.0 * y * along_y
    # radial's derivative with respect to each of k1 k2 k3 (over the denominator) and k4 k5 k6
    powers = np.column_stack([r2, r4, r6])
    d_radial = np.column_stack([powers * inverse_denominator[:, None], -powers * (radial * inverse_denominator)[:, None]])
    columns = [d_radial[:, 0], d_radial[:, 1], None, None, d_radial[:, 2], d_radial[:, 3], d_radial[:, 4], d_radial[:, 5]]
    d_coefficients = np.empty((len(x), 2, count))
    for index in range(count):
        if index == 2:  # p1
            d_coefficients[:, 0, index], d_coefficients[:, 1, index] = 2.0 * x * y, r2 + 2.0 * y * y
        elif index == 3:  # p2
            d_coefficients[:, 0, index], d_coefficients[:, 1, index] = r2 + 2.0 * x * x, 2.0 * x * y
        elif index >= 8:  # s1..s4
            power = r2 if index in (8, 10) else r4
            on_x = index in (8, 9)
            d_coefficients[:, 0, index], d_coefficients[:, 1, index] = (power, 0.0) if on_x else (0.0, power)
        else:
            d_coefficients[:, 0, index], d_coefficients[:, 1, index] = x * columns[index], y * columns[index]
    return d_point, d_coefficients


def undistort(distorted: np.ndarray, distortion: Sequence[float] | np.ndarray | None, lens_model: str = "opencv") -> np.ndarray:
    """(..., 2) distorted normalised coordinates -> ideal ones, by OpenCV's iteration to 1e-12."""
    if lens_model == "fisheye":
        return undistort_fisheye(distorted, np.zeros(4) if distortion is None else distortion)
    distorted = np.asarray(distorted, float)
    if distortion is None or not np.any(distortion):
        return distorted
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    points = np.ascontiguousarray(distorted.reshape(-1, 1, 2))
    coefficients = np.asarray(_coefficients(distortion), float) if np.size(distortion) <= 5 else _opencv_coefficients(distortion)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        ideal = cv2.undistortPointsIter(points, np.eye(3), coefficients, None, None, criteria)
    else:  # OpenCV 5 folded the iteration criteria into undistortPoints
        ideal = cv2.undistortPoints(points, np.eye(3), coefficients, R=None, P=None, criteria=criteria)
    return np.asarray(ideal).reshape(distorted.shape)


def distort_fisheye(normalised: np.ndarray, coefficients: Sequence[float] | np.ndarray) -> np.ndarray:
    """(..., 2) ideal normalised coordinates -> (..., 2) distorted ones (Kannala-Brandt, k1..k4)."""
    normalised = np.asarray(normalised, float)
    k1, k2, k3, k4 = _fisheye_coefficients(coefficients)
    r = np.hypot(normalised[..., 0], normalised[..., 1])
    theta = np.arctan(r)
    t2 = theta * theta
    theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(r > 1e-12, theta_d / r, 1.0)
    return normalised * scale[..., None]


def fisheye_jacobian(normalised: np.ndarray, coefficients: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``distortion_jacobian`` of the fisheye: (N, 2, 2) with respect to the ideal coordinates and
    (N, 2, 4) with respect to k1..k4. The distorted point is x theta_d / r; on the axis (r -> 0)
    its limits are the identity and zero."""
    k1, k2, k3, k4 = _fisheye_coefficients(coefficients)
    normalised = np.asarray(normalised, float).reshape(-1, 2)
    r = np.hypot(normalised[:, 0], normalised[:, 1])
    on_axis = r < 1e-12
    safe_r = np.where(on_axis, 1.0, r)
    theta = np.arctan(r)
    t2 = theta * theta
    theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    d_theta_d = (1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))) / (1.0 + r * r)
    scale = np.where(on_axis, 1.0, theta_d / safe_r)
    # d scale / d r, divided by r: the scale's gradient is that times the point itself.
    slope_over_r = np.where(on_axis, 0.0, (d_theta_d - scale) / (safe_r * safe_r))
    d_point = slope_over_r[:, None, None] * normalised[:, :, None] * normalised[:, None, :]
    d_point[:, 0, 0] += scale
    d_point[:, 1, 1] += scale
    powers = theta[:, None] ** np.array([3, 5, 7, 9]) / safe_r[:, None]
    powers[on_axis] = 0.0
    d_coefficients = normalised[:, :, None] * powers[:, None, :]
    return d_point, d_coefficients


def undistort_fisheye(distorted: np.ndarray, coefficients: Sequence[float] | np.ndarray) -> np.ndarray:
    """(..., 2) distorted normalised coordinates -> ideal ones (OpenCV's fisheye iteration)."""
    distorted = np.asarray(distorted, float)
    points = np.ascontiguousarray(distorted.reshape(-1, 1, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    ideal = cv2.fisheye.undistortPoints(points, np.eye(3), np.asarray(_fisheye_coefficients(coefficients), float), criteria=criteria)
    return np.asarray(ideal).reshape(distorted.shape)


def _fisheye_coefficients(coefficients: Sequence[float] | np.ndarray) -> tuple[float, float, float, float]:
    values = [float(c) for c in np.ravel(coefficients)]
    if len(values) > 4:
        raise ValueError(f"the fisheye lens model takes 4 coefficients (k1 k2 k3 k4), got {len(values)}")
    k1, k2, k3, k4 = values + [0.0] * (4 - len(values))
    return k1, k2, k3, k4


def pixels_from_normalised(K: np.ndarray, normalised: np.ndarray) -> np.ndarray:
    """(..., 2) (distorted) normalised coordinates -> (..., 2) pixels through K (with skew)."""
    normalised = np.asarray(normalised, float)
    return normalised @ K[:2, :2].T + K[:2, 2]


def normalised_from_pixels(K: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(..., 2) pixels -> (..., 2) normalised coordinates by inverting K (skew included;
    OpenCV's undistortion ignores skew, which is why K is inverted here, not there)."""
    pixels = np.asarray(pixels, float)
    y = (pixels[..., 1] - K[1, 2]) / K[1, 1]
    x = (pixels[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def project(
    K: np.ndarray, points: np.ndarray, distortion: Sequence[float] | np.ndarray | None = None, lens_model: str = "opencv"
) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) pixels: divide by depth, distort, apply K."""
    points = np.asarray(points, float)
    return pixels_from_normalised(K, distort(points[..., :2] / points[..., 2:3], distortion, lens_model))


def ideal_coordinates(
    pixels: np.ndarray, K: np.ndarray, distortion: Sequence[float] | np.ndarray | None, lens_model: str = "opencv"
) -> np.ndarray:
    """(..., 2) pixels -> (..., 2) ideal normalised coordinates: K inverted, lens undone."""
    return undistort(normalised_from_pixels(K, pixels), distortion, lens_model)


@dataclass(frozen=True)
class CameraModel:
    """THE camera, as calib computes it, rig records and exports it and fakes simulate it:
    intrinsics K (3, 3), the lens's coefficients (k1, k2, p1, p2[, k3], this module's lens
    model), the image size (width, height) in pixels and, when known, the covariance of
    ``parameter_names`` (fu, fv, skew, u0, v0, then any of k1 k2 p1 p2, in the calibration's
    order)."""

    K: np.ndarray
    distortion: np.ndarray
    image_size: tuple[int, int]
    covariance: np.ndarray | None = None
    parameter_names: tuple[str, ...] = ()
    lens_model: str = "opencv"  # one of LENS_MODELS; ``distortion`` holds its coefficients

    def __post_init__(self) -> None:
        if self.lens_model not in LENS_MODELS:
            raise ValueError(f"lens_model must be one of {', '.join(LENS_MODELS)}, got {self.lens_model!r}")
        if self.lens_model == "fisheye":
            _fisheye_coefficients(self.distortion)
        else:
            _opencv_coefficients(self.distortion)

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.K)

    @property
    def coefficient_names(self) -> tuple[str, ...]:
        """The names of ``distortion``'s entries, in its order."""
        return coefficient_names(self.lens_model)[: len(self.distortion)]

    @property
    def lens_coefficients(self) -> np.ndarray:
        """The coefficients as OpenCV's functions and the formats built on them take them: for
        ``opencv`` k1 k2 p1 p2 k3 (5), or 8 or 12 with the rational and thin-prism terms; for
        ``fisheye`` k1..k4."""
        if self.lens_model == "fisheye":
            return np.asarray(_fisheye_coefficients(self.distortion), float)
        return _opencv_coefficients(self.distortion)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points in the camera's frame -> (..., 2) pixels."""
        return project(self.K, points, self.distortion, self.lens_model)

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 2) ideal normalised coordinates (x / z, y / z) of their rays."""
        if self.lens_model == "fisheye":
            return undistort_fisheye(normalised_from_pixels(self.K, pixels), self.distortion)
        return ideal_coordinates(pixels, self.K, self.distortion if np.any(self.distortion) else None)
