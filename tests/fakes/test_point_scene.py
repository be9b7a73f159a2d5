import numpy as np

from calib import camera_matrix
from fakes.point_scene import project, simulate_motion_set

BOUNDS = (0.0, 0.0, 1279.0, 1023.0)


def test_points_are_on_the_plane_and_seen_in_every_frame():
    K = camera_matrix(1200.0, 1190.0, 0.5, 640.0, 512.0)
    scene = simulate_motion_set(K, BOUNDS, groups=4, seed=0, points_per_group=25, group_size=3)
    for group in scene.groups:
        assert np.allclose(group.points_camera_mm @ group.plane_normal, group.plane_distance_mm)
        moved = group.points_camera_mm[None] + group.translations_camera_mm[:, None]
        np.testing.assert_allclose(project(K, moved), group.true_moved_points)
        assert np.all((group.true_moved_points >= 0) & (group.true_moved_points <= [1279, 1023]))
        directions = group.translations_camera_mm / np.linalg.norm(group.translations_camera_mm, axis=1)[:, None]
        np.testing.assert_allclose(directions @ directions.T, np.eye(3), atol=1e-12)


def test_stage_moves_are_the_camera_translations_seen_from_the_stage():
    # The camera rides the stage, so a stage move delta shifts the scene by -R delta.
    K = camera_matrix(1000.0, 1000.0, 0.0, 640.0, 512.0)
    scene = simulate_motion_set(K, BOUNDS, groups=2, seed=1)
    R = scene.stage_to_camera
    for group in scene.groups:
        np.testing.assert_allclose(-group.moves_mm @ R.T, group.translations_camera_mm, atol=1e-9)


def test_noise_is_bounded_for_uniform_and_the_seed_reproduces_the_scene():
    K = camera_matrix(1000.0, 1000.0, 0.2, 0.0, 0.0)
    first = simulate_motion_set(K, (-512, -512, 512, 512), groups=3, seed=7, noise_px=0.5)
    again = simulate_motion_set(K, (-512, -512, 512, 512), groups=3, seed=7, noise_px=0.5)
    for a, b in zip(first.groups, again.groups, strict=True):
        np.testing.assert_array_equal(a.moved_points, b.moved_points)
        deviation = np.abs(a.moved_points - a.true_moved_points)
        assert deviation.max() <= 0.5 and deviation.max() > 0.4
