import numpy as np
import pytest

from calib import CalibrationError
from calib.geometry.homography import fit_homography, transfer


def random_homography(rng):
    H = np.eye(3) + rng.normal(scale=[[0.05, 0.05, 20], [0.05, 0.05, 20], [1e-5, 1e-5, 0]], size=(3, 3))
    return H / H[2, 2]


def test_exact_correspondences_give_the_homography():
    rng = np.random.default_rng(0)
    H = random_homography(rng)
    src = rng.uniform(0, 1000, size=(20, 2))
    fit = fit_homography(src, transfer(H, src))
    # OpenCV fits in single precision: about 1e-5 px on exact data, far below feature noise.
    np.testing.assert_allclose(fit.H / fit.H[2, 2], H, rtol=2e-5, atol=1e-8)
    assert fit.rms_px < 1e-4 and fit.inlier_count == 20


def test_robust_fit_rejects_outliers_that_ruin_least_squares():
    rng = np.random.default_rng(1)
    H = random_homography(rng)
    src = rng.uniform(0, 1000, size=(200, 2))
    dst = transfer(H, src) + rng.normal(scale=0.3, size=(200, 2))
    outliers = rng.choice(200, 60, replace=False)
    dst[outliers] += rng.uniform(30, 200, size=(60, 2)) * rng.choice([-1, 1], size=(60, 2))
    plain = fit_homography(src, dst)
    robust = fit_homography(src, dst, robust=True, inlier_threshold_px=2.0)
    probe = rng.uniform(0, 1000, size=(50, 2))
    robust_error = np.abs(transfer(robust.H, probe) - transfer(H, probe)).max()
    plain_error = np.abs(transfer(plain.H, probe) - transfer(H, probe)).max()
    assert robust_error < 1.0 < plain_error
    assert not robust.inliers[outliers].any()
    assert robust.inlier_count >= 130


def test_missing_points_are_skipped_and_too_few_are_an_error():
    rng = np.random.default_rng(2)
    H = random_homography(rng)
    src = rng.uniform(0, 1000, size=(6, 2))
    dst = transfer(H, src)
    dst[0] = np.nan
    fit = fit_homography(src, dst)
    assert not fit.inliers[0] and fit.inlier_count == 5
    dst[1:3] = np.nan
    with pytest.raises(CalibrationError, match="at least 4 correspondences, got 3"):
        fit_homography(src, dst)
