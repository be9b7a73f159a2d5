"""Plane homographies from point correspondences (wraps OpenCV)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calib.errors import CalibrationError

MIN_CORRESPONDENCES = 4


@dataclass(frozen=True)
class HomographyFit:
    """H maps source pixels to destination pixels: dst ~ H @ src (homogeneous).

    ``inliers`` is a (N,) bool mask; ``rms_px`` is the RMS transfer error of the inliers in
    the destination image.
    """

    H: np.ndarray
    inliers: np.ndarray
    rms_px: float

    @property
    def inlier_count(self) -> int:
        return int(self.inliers.sum())


def transfer(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (N, 2) pixels through the (3, 3) homography H; returns (N, 2)."""
    homogeneous = np.column_stack([points, np.ones(len(points))]) @ H.T
    return homogeneous[:, :2] / homogeneous[:, 2:3]


def fit_homography(
    src: np.ndarray,
    dst: np.ndarray,
    robust: bool = False,
    inlier_threshold_px: float = 2.0,
    seed: int = 0,
) -> HomographyFit:
    """Homography from (N, 2) correspondences.

    Without ``robust``: OpenCV's least-squares estimator (method 0), which is the normalised
    DLT (Hartley's centring and isotropic scaling) followed by Levenberg-Marquardt on the
    transfer error; every point is used. With ``robust``: ``cv2.USAC_MAGSAC``, for matched
    features with outliers, then the same least-squares fit on its inliers. OpenCV works in
    single precision here: exact correspondences come back within about 1e-5 px, far below
    any real feature noise.
    """
    src = np.ascontiguousarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.ascontiguousarray(dst, dtype=np.float64).reshape(-1, 2)
    if len(src) != len(dst):
        raise ValueError(f"src has {len(src)} points but dst has {len(dst)}")
    finite = np.isfinite(src).all(axis=1) & np.isfinite(dst).all(axis=1)
    if finite.sum() < MIN_CORRESPONDENCES:
        raise CalibrationError(f"a homography needs at least {MIN_CORRESPONDENCES} correspondences, got {int(finite.sum())}")
    inliers = finite.copy()
    if robust:
        cv2.setRNGSeed(seed)
        _, mask = cv2.findHomography(src[finite], dst[finite], cv2.USAC_MAGSAC, inlier_threshold_px, maxIters=10000, confidence=0.999)
        if mask is None:
            raise CalibrationError("no homography is consistent with the matches (MAGSAC found none)")
        inliers[np.flatnonzero(finite)] = mask.ravel().astype(bool)
        if inliers.sum() < MIN_CORRESPONDENCES:
            raise CalibrationError(f"only {int(inliers.sum())} matches agree on one homography")
    H, _ = cv2.findHomography(src[inliers], dst[inliers], 0)
    if H is None:
        raise CalibrationError("the correspondences do not determine a homography (collinear points?)")
    residual = transfer(H, src[inliers]) - dst[inliers]
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return HomographyFit(H=H, inliers=inliers, rms_px=rms)
