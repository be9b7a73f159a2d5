"""Validation by reconstruction's math: the rays' triangulation from a known stage move, the
planes found in a rebuilt cloud, and the calibration drawn from its covariance."""

import numpy as np
from scipy.spatial.transform import Rotation

from calib.camera import CameraModel, camera_matrix
from calib.selfcal.stage_geometry import StageGeometry
from calib.selfcal.validation import PointPairs, _camera_draws, epipolar_distance_px, find_planes, triangulate

CAMERA = CameraModel(camera_matrix(800.0, 790.0, 0.3, 322.0, 241.0), np.array([-0.12, 0.03, 0.001, -0.0005, 0.0]), (640, 480))
STAGE_TO_CAMERA = Rotation.from_rotvec(np.radians([2.0, -3.0, 1.5])).as_matrix()
GEOMETRY = StageGeometry(squareness_rad=(0.002, -0.001, 0.0015), scale_error=(0.001, -0.002, 0.0005))


def _seen(points_stage: np.ndarray, base_mm: np.ndarray, move_mm: np.ndarray) -> PointPairs:
    """The pixels of stage-frame points from a base position and after a move (both reported)."""
    base_centre = GEOMETRY.true_displacements(base_mm)
    moved_centre = GEOMETRY.true_displacements(base_mm + move_mm)
    base_px = CAMERA.project((points_stage - base_centre) @ STAGE_TO_CAMERA.T)
    moved_px = CAMERA.project((points_stage - moved_centre) @ STAGE_TO_CAMERA.T)
    count = len(points_stage)
    return PointPairs(
        np.zeros(count, int), np.zeros(count, int), base_px, moved_px, np.tile(base_mm, (count, 1)), np.tile(move_mm, (count, 1))
    )


def test_points_seen_from_a_known_move_are_rebuilt_where_they_are():
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-300, 300, 200), rng.uniform(-200, 200, 200), rng.uniform(700, 1400, 200)])
    base, move = np.array([-40.0, 25.0, -10.0]), np.array([120.0, -35.0, 60.0])
    pairs = _seen(points, base, move)
    rebuilt, parallax = triangulate(pairs, CAMERA, STAGE_TO_CAMERA, GEOMETRY)
    assert np.max(np.linalg.norm(rebuilt - points, axis=1)) < 1e-6
    assert np.all(parallax > 20.0)
    translation = STAGE_TO_CAMERA @ GEOMETRY.true_displacements(move)
    assert np.max(epipolar_distance_px(CAMERA, pairs.base_px, pairs.moved_px, translation)) < 1e-6
    # A point moved off its epipolar line by one pixel across it is one pixel off.
    shifted = pairs.moved_px.copy()
    shifted[:, 1] += 1.0
    distance = epipolar_distance_px(CAMERA, pairs.base_px, shifted, translation)
    assert np.all(distance < 1.05) and np.median(distance) > 0.2
    # The wrong stage geometry rebuilds them elsewhere: the map is used, not assumed ideal.
    elsewhere, _ = triangulate(pairs, CAMERA, STAGE_TO_CAMERA, StageGeometry())
    assert np.median(np.linalg.norm(elsewhere - points, axis=1)) > 0.1


def test_two_walls_of_a_noisy_cloud_are_found_apart():
    rng = np.random.default_rng(5)
    a, b = rng.uniform(0, 800, (2, 3000))
    left = np.column_stack([-a / np.sqrt(2), rng.uniform(-500, 500, 3000), 1000 - a / np.sqrt(2)])
    right = np.column_stack([b[:2000] / np.sqrt(2), rng.uniform(-500, 500, 2000), 1000 - b[:2000] / np.sqrt(2)])
    stray = rng.uniform([-500, -500, 300], [500, 500, 1500], (100, 3))
    cloud = np.concatenate([left, right, stray]) + rng.normal(0, 0.5, (5100, 3))
    labels = find_planes(cloud, np.zeros(3))
    assert set(np.unique(labels)) == {-1, 0, 1}
    assert np.mean(labels[:3000] == 0) > 0.95 and np.mean(labels[3000:5000] == 1) > 0.95
    assert np.mean(labels[5000:] == -1) > 0.8  # the stray points belong to neither


def test_the_calibration_is_drawn_from_its_covariance():
    names = ("fu", "fv", "skew", "u0", "v0", "k1", "k2", "p1", "p2")
    sigma = np.array([0.7, 0.6, 0.1, 0.9, 0.8, 1e-3, 2e-3, 1e-4, 1e-4])
    covariance = np.diag(sigma**2)
    covariance[0, 1] = covariance[1, 0] = 0.9 * sigma[0] * sigma[1]
    camera = CameraModel(CAMERA.K, CAMERA.distortion[:4], CAMERA.image_size, covariance, names)
    draws = _camera_draws(camera, 4000, np.random.default_rng(0))
    values = np.array([[d.K[0, 0], d.K[1, 1], d.K[0, 1], d.K[0, 2], d.K[1, 2], *d.distortion[:4]] for d in draws])
    assert np.allclose(
        values.mean(axis=0), [800.0, 790.0, 0.3, 322.0, 241.0, -0.12, 0.03, 0.001, -00.0005], atol=4 * sigma / np.sqrt(4000) + 1e-12
    )
    assert np.allclose(values.std(axis=0), sigma, rtol=0.06)
    assert abs(np.corrcoef(values[:, 0], values[:, 1])[0, 1] - 0.9) < 0.02
