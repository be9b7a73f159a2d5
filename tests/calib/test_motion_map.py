import numpy as np
import pytest

from calib.camera import camera_matrix
from calib.selfcal.motion_map import MotionModel
from calib.selfcal.refine import RefinedSolution, transfer_points


def solution(distortion):
    return RefinedSolution(
        K=camera_matrix(1000.0, 990.0, 0.2, 511.5, 380.5),
        std={},
        distortion=np.asarray(distortion, float),
        stage_to_camera=np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
        planes=np.array([[0.0001, -0.0002, 0.001], [0.0, 0.0, 0.0008]]),
        rms_px=0.0,
        frame_rms_px=[],
        covariance=np.zeros((9, 9)),
        seed=None,
        seed_rms_px=0.0,
        evaluations=0,
    )


@pytest.mark.parametrize("image_size", [(1024, 768), (1030, 771)])
@pytest.mark.parametrize("distortion", [(0.0, 0.0, 0.0, 0.0), (-0.08, 0.01, 0.001, -0.001)])
def test_warping_a_ramp_reads_back_the_model_motion_of_every_pixel(image_size, distortion):
    # A float image equal to its own column (row) coordinate resamples, bilinearly and
    # exactly, to the moved x (y) the map gives each base pixel: every strip and edge is seen.
    refined = solution(distortion)
    model = MotionModel(refined, image_size)
    width, height = image_size
    side = 2 * max(width, height)
    ramp_x = np.tile(np.arange(side, dtype=np.float32), (side, 1))
    move = np.array([20.0, -15.0, 30.0])
    warped_x = model.warp_back(ramp_x, 1, move)
    warped_y = model.warp_back(np.ascontiguousarray(ramp_x.T), 1, move)
    assert warped_x.shape == (height, width)
    rows, columns = np.mgrid[0:height, 0:width]
    exact = transfer_points(refined, 1, np.column_stack([columns.ravel(), rows.ravel()]).astype(float), move)
    inside = np.all((exact >= 0) & (exact < side - 1), axis=1)
    assert inside.mean() > 0.9
    error = np.column_stack([warped_x.ravel(), warped_y.ravel()])[inside] - exact[inside]
    assert np.abs(error).max() < 2e-3


def test_transfer_is_the_models_exact_motion():
    refined = solution((-0.08, 0.01, 0.001, -0.001))
    model = MotionModel(refined, (1024, 768))
    points = np.array([[0.0, 0.0], [1023.0, 767.0], [400.25, 300.75]])
    move = np.array([10.0, 20.0, -30.0])
    np.testing.assert_allclose(model.transfer(0, points, move), transfer_points(refined, 0, points, move), atol=1e-9)


@pytest.mark.parametrize("distortion", [(0.0, 0.0, 0.0, 0.0), (-0.08, 0.01, 0.001, -0.001)])
def test_a_track_is_read_back_through_the_map_the_frame_was_warped_by(distortion):
    # A ramp warped by the move's map reads, at any pixel (fractional ones by the bilinear
    # interpolation Lucas-Kanade uses), where ``at`` says the map carried it from: to float32's
    # precision, far below the map's own 1e-3 px from the exact motion.
    refined = solution(distortion)
    model = MotionModel(refined, (1024, 768))
    move = np.array([20.0, -15.0, 30.0])
    move_map = model.move_map(1, move)
    side = 2048
    ramp_x = np.tile(np.arange(side, dtype=np.float32), (side, 1))
    warped_x = move_map.warp_back(ramp_x)
    warped_y = move_map.warp_back(np.ascontiguousarray(ramp_x.T))
    points = np.random.default_rng(0).uniform([0, 0], [1022, 766], size=(500, 2))
    read = np.column_stack([cv2_bilinear(warped_x, points), cv2_bilinear(warped_y, points)])
    carried = move_map.at(points)
    inside = np.all((carried > 1) & (carried < side - 2), axis=1)  # the ramp is zero outside itself
    assert inside.mean() > 0.8
    np.testing.assert_allclose(carried[inside], read[inside], atol=2e-4)
    whole = np.mgrid[0:768:7, 0:1024:7][::-1].reshape(2, -1).T.astype(float)
    exact = transfer_points(refined, 1, whole, move)
    assert np.abs(move_map.at(whole) - exact).max() < 3e-3  # the grid's interpolation, not more
    np.testing.assert_allclose(model.mapped(1, points, move), move_map.at(points), atol=1e-12)


def cv2_bilinear(image, points):
    import cv2

    sampled = cv2.remap(image, points[:, 0:1].astype(np.float32), points[:, 1:2].astype(np.float32), cv2.INTER_LINEAR)
    return sampled.ravel().astype(float)
