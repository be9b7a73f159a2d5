"""The one lens model: OpenCV's radial-tangential polynomial, its inverse and its derivative."""

import cv2
import numpy as np
import pytest

from calib.camera import camera_matrix, distort, distortion_jacobian, ideal_coordinates, project

K = camera_matrix(1400.0, 1390.0, 0.0, 968.2, 591.7)  # OpenCV's projectPoints has no skew
COEFFICIENTS = np.array([-0.06, 0.015, 0.0004, -0.0003, 0.002])


def points(count=200, seed=3):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-400, 400, count), rng.uniform(-250, 250, count), rng.uniform(800, 1200, count)])


def test_projection_matches_opencv_project_points():
    scene = points()
    expected, _ = cv2.projectPoints(scene, np.zeros(3), np.zeros(3), K, COEFFICIENTS)
    np.testing.assert_allclose(project(K, scene, COEFFICIENTS), expected.reshape(-1, 2), atol=1e-9)


def test_undistortion_inverts_the_model_with_skew():
    skewed = camera_matrix(1000.0, 1000.0, 0.2, 511.5, 511.5)
    scene = points()
    ideal = scene[:, :2] / scene[:, 2:]
    np.testing.assert_allclose(ideal_coordinates(project(skewed, scene, COEFFICIENTS), skewed, COEFFICIENTS), ideal, atol=1e-10)
    assert np.array_equal(distort(ideal, None), ideal) and np.array_equal(distort(ideal, np.zeros(4)), ideal)


def test_the_jacobian_matches_finite_differences():
    normalised = points()[:, :2] / points()[:, 2:]
    coefficients = COEFFICIENTS[:4]
    d_point, d_coefficients = distortion_jacobian(normalised, coefficients)
    step = 1e-7
    for axis in range(2):
        shift = np.zeros(2)
        shift[axis] = step
        numeric = (distort(normalised + shift, coefficients) - distort(normalised - shift, coefficients)) / (2 * step)
        np.testing.assert_allclose(d_point[:, :, axis], numeric, atol=1e-7)
    for index in range(4):
        shift = np.zeros(4)
        shift[index] = step
        numeric = (distort(normalised, coefficients + shift) - distort(normalised, coefficients - shift)) / (2 * step)
        np.testing.assert_allclose(d_coefficients[:, :, index], numeric, atol=1e-7)


def test_more_than_twelve_coefficients_are_refused():
    # 8 and 12 are OpenCV's rational and thin-prism models (tests/calib/test_lens_models.py); 14 adds a tilted sensor.
    with pytest.raises(ValueError, match="up to 12 coefficients"):
        distort(np.zeros((1, 2)), np.zeros(14))
