import cv2
import numpy as np

from calib.selfcal import tracking
from fakes.render import Renderer
from fakes.world import WorldCamera, default_world


def rendered(width_px, height_px):
    world = default_world(3)
    world.camera = WorldCamera(
        width_px=width_px, height_px=height_px, fu=width_px, fv=width_px, u0=(width_px - 1) / 2, v0=(height_px - 1) / 2
    )
    return Renderer(world).render(world)


def test_a_frame_of_one_tile_gets_opencvs_own_corners():
    image = rendered(800, 600)
    expected = cv2.goodFeaturesToTrack(image, 300, 0.01, 12.0, blockSize=7).reshape(-1, 2)
    np.testing.assert_array_equal(tracking.base_corners(tracking.describe(image), max_corners=300), expected)


def test_a_large_frame_is_searched_in_tiles_and_its_corners_stay_spaced_and_spread():
    image = rendered(2100, 1500)  # 3 x 2 tiles
    corners = tracking.base_corners(tracking.describe(image), max_corners=600, min_distance_px=12.0)
    assert 500 <= len(corners) <= 600
    distances = np.linalg.norm(corners[:, None] - corners[None], axis=2)
    np.fill_diagonal(distances, np.inf)
    assert distances.min() >= 12.0
    per_tile, _, _ = np.histogram2d(corners[:, 0], corners[:, 1], bins=[np.linspace(0, 2100, 4), np.linspace(0, 1500, 3)])
    assert per_tile.min() >= 80  # each tile holds its share (100), none left to the strongest


def test_corners_of_neighbouring_tiles_closer_than_the_spacing_keep_the_first():
    points = np.array([[1020.0, 50.0], [1030.0, 52.0], [1030.0, 70.0], [1021.0, 60.0]])
    np.testing.assert_array_equal(tracking._spaced(points, 12.0), points[[0, 2]])


def test_retracking_checked_corners_measures_them_forward_only_and_drops_the_rest():
    image = rendered(640, 480)
    base = tracking.describe(image)
    corners = tracking.base_corners(base, max_corners=300)
    shift = np.array([0.3, -0.2])  # what the model missed: the warped frame is the base moved by it
    warped = cv2.warpAffine(image, np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]]), (640, 480), flags=cv2.INTER_LINEAR)
    plus_ten = lambda points: points + 10.0  # noqa: E731 (the model's motion: a plain shift)
    checked_both_ways = tracking.track_through_map(base, corners, warped, plus_ten)
    kept = np.all(np.isfinite(checked_both_ways), axis=1)
    assert kept.mean() > 0.9
    np.testing.assert_allclose(np.median(checked_both_ways[kept] - corners[kept], axis=0), shift + 10.0, atol=0.02)
    checked = kept.copy()
    checked[::2] = False
    forward_only = tracking.track_through_map(base, corners, warped, plus_ten, checked=checked)
    np.testing.assert_array_equal(forward_only[checked], checked_both_ways[checked])
    assert np.isnan(forward_only[~checked]).all()


def test_a_frame_whose_exposure_changed_is_matched_to_its_base_brightness():
    from calib.selfcal.tracking import matched_brightness

    rng = np.random.default_rng(4)
    base = np.clip(rng.normal(120, 40, (200, 240)), 0, 255).astype(np.uint8)
    brighter = np.clip(base.astype(float) * 1.12, 0, 255).astype(np.uint8)
    matched = matched_brightness(brighter, base)
    assert np.sqrt(np.mean((matched.astype(float) - base) ** 2)) < 1.0 < np.sqrt(np.mean((brighter.astype(float) - base) ** 2))
    # A frame whose brightness already matches is tracked as it is, not requantised.
    assert matched_brightness(base, base) is base


def test_tracks_that_stay_put_on_the_sensor_while_the_scene_moves_are_counted():
    from calib.selfcal.tracking import count_static

    corners = np.array([[100.0, 100.0], [200.0, 150.0], [300.0, 80.0], [50.0, 60.0]])
    H = np.array([[1.0, 0.0, 12.0], [0.0, 1.0, -5.0], [0.0, 0.0, 1.0]])  # the scene moves 13 px
    moved = corners + np.array([12.0, -5.0])
    moved[1] = corners[1] + 0.2  # a dust spot: where it was
    moved[3] = np.nan  # not tracked
    assert count_static(corners, moved, H) == 1
    assert count_static(corners, moved, np.eye(3)) == 0  # no motion expected: nothing to tell apart
