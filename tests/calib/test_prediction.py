import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.geometry.homography import transfer
from calib.selfcal import sequence
from calib.selfcal.prediction import MovePredictor, ReferenceGroup
from calib.selfcal.sequence import calibrate_sequence
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import WorldCamera, default_world

K = np.array([[1000.0, 0.3, 640.0], [0.0, 990.0, 500.0], [0.0, 0.0, 1.0]])
R = Rotation.from_euler("xyz", [4.0, -7.0, 12.0], degrees=True).as_matrix()
NORMAL = np.array([0.1, -0.05, 1.0]) / np.linalg.norm([0.1, -0.05, 1.0])
DISTANCE_MM = 900.0  # of the plane from the camera at the stage's origin
SIZE = (1280, 1000)
PROBES = np.array([[x, y] for x in np.linspace(0, 1279, 5) for y in np.linspace(0, 999, 5)])


def true_homography(base_mm, move_mm, normal=NORMAL, distance_mm=DISTANCE_MM):
    """Base -> moved pixels of a plane for a camera riding a stage: a stage move shifts scene
    points by -R move, so the plane seen from ``base_mm`` is at distance d - n.R base."""
    distance = distance_mm - normal @ R @ np.asarray(base_mm, float)
    H = K @ (np.eye(3) - np.outer(R @ np.asarray(move_mm, float), normal) / distance) @ np.linalg.inv(K)
    return H / H[2, 2] * 1.7  # any scale: homographies are fitted up to one


def reference(base_mm, moves_mm, **plane):
    moves = np.asarray(moves_mm, float)
    return ReferenceGroup(np.asarray(base_mm, float), moves, [true_homography(base_mm, m, **plane) for m in moves])


FIRST = reference([0.0, 0.0, 0.0], [[120.0, 0.0, 0.0], [0.0, 0.0, 150.0]])
SECOND = reference([40.0, -30.0, 20.0], [[0.0, 130.0, 0.0], [100.0, 0.0, 100.0]])


def max_error_px(H, expected):
    return np.linalg.norm(transfer(H, PROBES) - transfer(expected, PROBES), axis=1).max()


def test_two_groups_of_two_moves_predict_any_other_group_exactly():
    predictor = MovePredictor.from_groups([FIRST, SECOND], SIZE)
    assert predictor is not None
    rng = np.random.default_rng(0)
    for _ in range(20):
        base, move = rng.uniform(-100, 100, 3), rng.uniform(-200, 200, 3)
        assert max_error_px(predictor.homography(base, move), true_homography(base, move)) < 1e-6


def test_groups_that_see_different_planes_predict_nothing():
    tilted = np.array([0.4, 0.0, 1.0]) / np.linalg.norm([0.4, 0.0, 1.0])
    other_plane = reference(SECOND.base_mm, SECOND.moves_mm, normal=tilted, distance_mm=700.0)
    assert MovePredictor.from_groups([FIRST, other_plane], SIZE) is None


def test_moves_in_a_plane_predict_only_moves_in_that_plane():
    flat_first = reference([0.0, 0.0, 0.0], [[120.0, 0.0, 0.0], [0.0, 90.0, 0.0]])
    flat_second = reference([50.0, 20.0, 0.0], [[80.0, 80.0, 0.0], [-70.0, 70.0, 0.0]])
    predictor = MovePredictor.from_groups([flat_first, flat_second], SIZE)
    assert predictor is not None
    in_plane = ([-30.0, 60.0, 0.0], [100.0, -40.0, 0.0])
    assert max_error_px(predictor.homography(*in_plane), true_homography(*in_plane)) < 1e-6
    assert predictor.homography([-30.0, 60.0, 0.0], [0.0, 0.0, 100.0]) is None
    assert predictor.homography([0.0, 0.0, 50.0], [100.0, 0.0, 0.0]) is None


@pytest.fixture(scope="module")
def undistorted_sequence():
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    return render_sequence(world, random_translation_groups(6, seed=5))


def test_later_groups_are_tracked_from_predicted_maps_and_calibrate_as_well(undistorted_sequence):
    result = calibrate_sequence(undistorted_sequence, with_distortion=False)
    matched = {frame.group for frame in result.frames if frame.role == "move" and frame.tentative_matches > 0}
    assert matched == {1, 2}  # the reference groups only; the rest were predicted
    assert result.frames_rejected == 0
    error = result.refined.parameters() - np.array([640.0, 640.0, 0.2, 319.5, 255.5])
    assert np.all(np.abs(error) < 4 * np.array([result.refined.std[n] for n in ("fu", "fv", "skew", "u0", "v0")]) + 0.02)


def test_a_distorting_lens_is_predicted_roughly_and_searched_deeper(monkeypatch):
    world = default_world(6)
    world.camera = WorldCamera(
        width_px=800, height_px=500, fu=580.0, fv=580.0, u0=401.0, v0=247.0, distortion=(-0.06, 0.015, 0.0004, -0.0003, 0.0)
    )
    frames = render_sequence(world, random_translation_groups(5, seed=6))
    first_levels = []
    track = sequence.tracking.track

    def recorded(*args, levels=sequence.tracking.TRACK_PYRAMID_LEVELS, **kwargs):
        first_levels.append(levels[0])
        return track(*args, levels=levels, **kwargs)

    monkeypatch.setattr(sequence.tracking, "track", recorded)
    result = calibrate_sequence(frames, with_distortion=True)
    predicted = {frame.group for frame in result.frames if frame.role == "move" and frame.tentative_matches == 0}
    assert predicted == {3, 4, 5} and result.frames_rejected == 0
    # SIFT maps start one level up; the predicted ones, pixels off where the lens bends the
    # image, from PREDICTED_FIRST_LEVEL.
    assert sorted(first_levels) == [1] * 4 + [sequence.PREDICTED_FIRST_LEVEL] * 6
    truth = np.array([580.0, 580.0, 0.0, 401.0, 247.0])
    sigma = np.array([result.refined.std[n] for n in ("fu", "fv", "skew", "u0", "v0")])
    assert np.all(np.abs(result.refined.parameters() - truth) < 4 * sigma + 0.05)


def test_a_frame_whose_prediction_is_wrong_is_matched_by_sift_instead(undistorted_sequence):
    # Group 5's stage positions all recorded 400 mm off: its moves are right, so the
    # calibration can use it, but the plane distance its base offset predicts is not.
    frames = [
        dataclasses.replace(f, stage_position_mm=tuple(np.add(f.stage_position_mm, (0.0, 0.0, 400.0)))) if f.group == 5 else f
        for f in undistorted_sequence
    ]
    offset = np.array([0.0, 0.0, 400.0])
    base = next(f for f in undistorted_sequence if f.group == 5 and f.role == "base")
    tracked = calibrate_sequence(frames, with_distortion=False)
    moved = [f for f in tracked.frames if f.group == 5 and f.role == "move"]
    assert all(f.used and f.tentative_matches > 0 for f in moved)
    assert tracked.frames_rejected == 0
    # The prediction itself was off by far more than Lucas-Kanade reaches.
    first_two = [f for f in undistorted_sequence if f.group in (1, 2)]
    predictor = sequence_predictor(first_two)
    move = np.subtract(next(f for f in undistorted_sequence if f.group == 5 and f.role == "move").stage_position_mm, base.stage_position_mm)
    right = predictor.homography(np.asarray(base.stage_position_mm), move)
    wrong = predictor.homography(np.asarray(base.stage_position_mm) + offset, move)
    assert max_error_px(wrong, right) > 20


def sequence_predictor(frames):
    """The predictor calibrate_sequence fits to these (reference) groups' SIFT tracks."""
    groups = sequence._groups(frames)
    reports, size = sequence._screen_frames(frames)
    tracks = [sequence._track_group(*groups[g], reports, size, 800) for g in sorted(groups)]
    predictor = MovePredictor.from_groups([t.reference() for t in tracks if t is not None], size)
    assert predictor is not None
    return predictor
