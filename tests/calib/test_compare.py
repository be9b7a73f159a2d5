"""Projection difference and projection uncertainty, and the split-halves check."""

import numpy as np
import pytest

from calib import SequenceCalibration, calibrate_translation_groups, camera_matrix
from calib.camera import CameraModel
from calib.compare import compare, image_grid, projection_uncertainty
from calib.selfcal.split import calibrate_halves
from fakes.point_scene import simulate_motion_set

SIZE = (1280, 800)
NAMES = ("fu", "fv", "skew", "u0", "v0", "k1", "k2", "p1", "p2")
DISTORTION = np.array([-0.1, 0.02, 0.0005, -0.0004])


def model(u0=640.0, covariance=None):
    return CameraModel(camera_matrix(1000.0, 1000.0, 0.0, u0, 400.0), DISTORTION, SIZE, covariance, NAMES if covariance is not None else ())


def test_a_model_against_itself_and_against_a_shifted_principal_point():
    same = compare(model(), model())
    assert np.max(same.difference_px) < 1e-9 and "neither model has an uncertainty" in same.verdict()
    shifted = compare(model(), model(u0=641.0))
    # Near the centre a 1 px shift of u0 moves projections by 1 px; the lens bends that a little at the edges.
    centre = shifted.difference_px[shifted.grid.shape[0] // 2, shifted.grid.shape[1] // 2]
    assert centre == pytest.approx(1.0, abs=1e-3) and np.all(np.abs(shifted.difference_px - 1.0) < 0.2)


def test_projection_uncertainty_follows_the_covariance():
    covariance = np.zeros((9, 9))
    covariance[3, 3] = 0.01  # u0 known to 0.1 px, everything else exact
    sigma = projection_uncertainty(model(covariance=covariance), image_grid(SIZE, 8))
    np.testing.assert_allclose(sigma, 0.1, rtol=1e-5)
    covariance[0, 0] = 0.04  # fu to 0.2 px: the uncertainty now grows away from the centre
    sigma = projection_uncertainty(model(covariance=covariance), image_grid(SIZE, 8))
    assert sigma[0, 0] > sigma[sigma.shape[0] // 2, sigma.shape[1] // 2] >= 0.1 - 1e-9


def test_a_shift_beyond_the_uncertainty_is_not_consistent_and_within_it_is():
    covariance = np.diag([0.01, 0.01, 0.0001, 0.04, 0.04, 0, 0, 0, 0])
    assert not compare(model(covariance=covariance), model(u0=641.0, covariance=covariance)).consistent
    near = compare(model(covariance=covariance), model(u0=640.2, covariance=covariance))
    assert near.consistent and near.verdict().endswith("consistent")
    with pytest.raises(ValueError, match="different image sizes"):
        compare(model(), CameraModel(model().K, DISTORTION, (640, 400)))


def test_two_halves_of_a_noisy_motion_set_agree_within_their_uncertainty():
    truth = camera_matrix(1400.0, 1395.0, 0.3, 960.0, 600.0)
    scene = simulate_motion_set(truth, (0, 0, 1919, 1199), 8, seed=2, points_per_group=200, noise_px=0.05, distortion=list(DISTORTION))
    solved = calibrate_translation_groups(scene.groups, image_size=(1920, 1200), with_distortion=True)
    sequence = SequenceCalibration(
        solved.linear, solved.refined, image_size=(1920, 1200), observations=list(scene.groups), with_distortion=True
    )
    split = calibrate_halves(sequence)
    assert split.groups_a == [1, 3, 5, 7] and split.groups_b == [2, 4, 6, 8]
    halves = [s.camera_model((1920, 1200)) for s in (split.a, split.b)]
    assert compare(*halves).consistent
    short = SequenceCalibration(solved.linear, solved.refined, observations=list(scene.groups)[:6], with_distortion=True)
    with pytest.raises(Exception, match="needs at least 8 usable groups"):
        calibrate_halves(short)
