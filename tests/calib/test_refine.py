import numpy as np
import pytest
from scipy.optimize._numdiff import approx_derivative
from scipy.spatial.transform import Rotation

from calib import calibrate_translation_groups, camera_matrix
from calib.selfcal import refine as refine_module
from calib.selfcal.refine import refine
from fakes.point_scene import simulate_motion_set

PAPER_BOUNDS = (-512.0, -512.0, 512.0, 512.0)
PAPER_TRUTH = np.array([1000.0, 1000.0, 0.2, 0.0, 0.0])


def paper_scene(seed, noise_px, groups=8, **kwargs):
    return simulate_motion_set(camera_matrix(*PAPER_TRUTH), PAPER_BOUNDS, groups, seed=seed, noise_px=noise_px, **kwargs)


LENSES = {
    True: [-0.1, 0.02, 0.001, -0.002],
    5: [-0.1, 0.02, 0.001, -0.002, -0.01],
    6: [-0.1, 0.02, 0.001, -0.002, -0.01, 0.05],
    8: [-0.1, 0.02, 0.001, -0.002, -0.01, 0.05, 0.01, 0.002],
    "fisheye": [0.02, -0.005, 0.001, 0.0003],
    (0, 1, 2, 3, 4, 8, 9, 10, 11): [-0.1, 0.02, 0.001, -0.002, -0.01, 0.003, -0.001, 0.002, 0.0015],
}
PRISM = (0, 1, 2, 3, 4, 8, 9, 10, 11)


@pytest.mark.parametrize("with_distortion", [False, True, 5, 6, 8, "fisheye", PRISM])
def test_analytic_jacobian_matches_finite_differences(with_distortion):
    scene = paper_scene(0, 1.0, groups=3, group_size=3)
    observations = refine_module._as_observations(scene.groups)
    layout = refine_module._Layout(observations, with_distortion)
    homographies = refine_module.fit_group_homographies(observations)
    x = refine_module.initial_parameters(observations, homographies, scene.K, with_distortion)
    if with_distortion:
        x[layout.distortion_slice] = LENSES[with_distortion]
    analytic = refine_module._jacobian(x, layout).toarray()
    numeric = approx_derivative(refine_module._residuals, x, method="3-point", args=(layout,))
    scale = np.abs(numeric).max(axis=0) + 1e-9
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-5


def test_noise_free_points_give_the_exact_camera_from_a_wrong_seed():
    scene = paper_scene(1, 0.0)
    wrong = camera_matrix(1040.0, 970.0, 3.0, 15.0, -12.0)
    solution = refine(scene.groups, seed=wrong)
    np.testing.assert_allclose(solution.parameters(), PAPER_TRUTH, atol=1e-6)
    assert solution.rms_px < 1e-8
    # The angle between the rotations from their relative rotation vector: arccos of the trace
    # cannot tell an angle below sqrt(2 eps) = 2.1e-8 from zero.
    angle = Rotation.from_matrix(solution.stage_to_camera.T @ scene.stage_to_camera).magnitude()
    assert angle < 1e-9


@pytest.mark.parametrize(
    ("with_distortion", "coefficients"),
    [
        (True, [-0.15, 0.04, 0.0008, -0.0006]),
        (5, [-0.28, 0.09, 0.0003, 0.0002, -0.015]),
        (8, [-0.28, 0.09, 0.0003, 0.0002, -0.015, 0.05, 0.01, 0.002]),
        (PRISM, [-0.28, 0.09, 0.0003, 0.0002, -0.015, 0.0, 0.0, 0.0, 0.002, -0.001, 0.0015, 0.0005]),
    ],
)
def test_distortion_is_recovered_with_the_intrinsics(with_distortion, coefficients):
    truth = camera_matrix(1400.0, 1395.0, 0.0, 960.0, 600.0)
    scene = simulate_motion_set(truth, (0, 0, 1919, 1199), 8, seed=2, points_per_group=40, distortion=coefficients)
    result = calibrate_translation_groups(scene.groups, image_size=(1920, 1200), with_distortion=with_distortion)
    np.testing.assert_allclose(result.refined.K, truth, atol=1e-6)
    np.testing.assert_allclose(result.refined.distortion, coefficients, atol=1e-7)
    prism = ("k1", "k2", "p1", "p2", "k3", "s1", "s2", "s3", "s4")  # k4 k5 k6 held at zero
    estimated = prism if with_distortion == PRISM else refine_module.LENS_COEFFICIENT_NAMES[: len(coefficients)]
    assert tuple(result.refined.std) == ("fu", "fv", "skew", "u0", "v0", *estimated)


def test_a_fisheye_is_refined_exactly_from_a_pinhole_seed_and_not_by_the_largest_opencv_model():
    # A 150-degree lens (the points reach 72 degrees off the axis): the refinement seeded with
    # K 10 % off and the equidistant lens (k1..k4 at zero) lands on the truth; OpenCV's model
    # with k3 and the rational k4 cannot hold the same points and leaves fu 0.1 % off.
    truth = camera_matrix(540.0, 541.0, 0.2, 511.5, 510.0)
    coefficients = [0.02, -0.005, 0.001, 0.0003]
    scene = simulate_motion_set(
        truth, (0, 0, 1023, 1023), 8, seed=2, points_per_group=60, distortion=coefficients, lens_model="fisheye", group_size=3
    )
    wrong = camera_matrix(600.0, 600.0, 0.0, 530.0, 490.0)
    fisheye = refine(scene.groups, seed=wrong, with_distortion="fisheye")
    np.testing.assert_allclose(fisheye.K, truth, atol=1e-6)
    np.testing.assert_allclose(fisheye.distortion, coefficients, atol=1e-9)
    assert fisheye.lens_model == "fisheye" and tuple(fisheye.std)[5:] == ("k1", "k2", "k3", "k4")
    assert fisheye.camera_model((1024, 1024)).lens_model == "fisheye"
    rational = refine(scene.groups, seed=wrong, with_distortion=6)
    assert rational.rms_px > 0.02 and abs(rational.fu - 540.0) > 0.3


def test_refinement_is_never_worse_than_its_seed_on_the_benchmark_geometry():
    for seed in range(12):
        scene = paper_scene(seed, 1.0)
        result = calibrate_translation_groups(scene.groups, image_size=(1024, 1024), image_center=(0.0, 0.0))
        linear_error = np.linalg.norm(result.linear.parameters() - PAPER_TRUTH)
        refined_error = np.linalg.norm(result.refined.parameters() - PAPER_TRUTH)
        assert refined_error <= linear_error, seed
        assert result.refined.rms_px <= result.refined.seed_rms_px


def test_standard_deviations_are_honest():
    # Over repeated noisy trials the errors divided by the reported 1-sigma have unit spread.
    z_scores = []
    for seed in range(40):
        scene = paper_scene(100 + seed, 0.5, noise="gaussian")
        result = calibrate_translation_groups(scene.groups, image_size=(1024, 1024), image_center=(0.0, 0.0))
        std = np.array([result.refined.std[name] for name in ("fu", "fv", "skew", "u0", "v0")])
        z_scores.append((result.refined.parameters() - PAPER_TRUTH) / std)
    spread = np.sqrt(np.mean(np.square(z_scores), axis=0))
    assert np.all((spread > 0.7) & (spread < 1.4)), spread


def test_unseen_points_are_left_out_and_reported_frames_match_the_input():
    scene = paper_scene(3, 0.2)
    group = scene.groups[0]
    moved = group.moved_points.copy()
    moved[0, :5] = np.nan
    patched = refine_module.Observations(group.base_points, moved, group.moves_mm)
    groups = [patched, *list(scene.groups[1:])]
    solution = refine(groups, image_size=(1024, 1024), image_center=(0.0, 0.0))
    assert len(solution.frame_rms_px) == 8
    assert all(len(frames) == 3 for frames in solution.frame_rms_px)
    assert np.all(np.abs(solution.parameters() - PAPER_TRUTH) < 10)


def test_inconsistent_group_shapes_are_rejected_with_the_group_number():
    scene = paper_scene(4, 0.0, groups=5)
    group = scene.groups[2]
    broken = refine_module.Observations(group.base_points, group.moved_points[:1], group.moves_mm)
    with pytest.raises(ValueError, match="group 3: moved_points has shape"):
        refine([*list(scene.groups[:2]), broken], seed=scene.K)


def test_the_refined_model_transfers_base_pixels_to_where_the_moved_frame_sees_them():
    truth = camera_matrix(1200.0, 1190.0, 0.8, 640.0, 512.0)
    coefficients = [-0.1, 0.02, 0.0005, -0.0004]
    scene = simulate_motion_set(truth, (0, 0, 1279, 1023), 6, seed=9, points_per_group=30, distortion=coefficients)
    result = calibrate_translation_groups(scene.groups, image_size=(1280, 1024), with_distortion=True)
    for index, group in enumerate(scene.groups):
        for move, expected in zip(group.moves_mm, group.true_moved_points, strict=True):
            predicted = refine_module.transfer_points(result.refined, index, group.true_base_points, move)
            np.testing.assert_allclose(predicted, expected, atol=1e-6)


def test_a_zero_skew_refit_holds_skew_and_says_what_it_costs():
    truth = camera_matrix(1400.0, 1395.0, 0.0, 960.0, 600.0)
    scene = simulate_motion_set(truth, (0, 0, 1919, 1199), 8, seed=4, points_per_group=40, noise_px=0.1)
    free = refine(scene.groups, seed=scene.K, with_distortion=True)
    held = refine(scene.groups, seed=free, with_distortion=True, fixed_skew=0.0)
    assert held.skew == 0.0 and held.std["skew"] == 0.0
    assert np.all(held.covariance[2] == 0.0) and np.all(np.diag(held.covariance)[[0, 1, 3, 4]] > 0)
    # Skew is truly 0 here: holding it costs almost nothing and moves nothing beyond its noise.
    assert held.rms_px >= free.rms_px - 1e-12 and held.rms_px - free.rms_px < 1e-3
    assert abs(held.fu - free.fu) < 3 * free.std["fu"]
    skewed = simulate_motion_set(camera_matrix(1000.0, 1000.0, 2.0, 0.0, 0.0), PAPER_BOUNDS, 8, seed=5, noise_px=0.1)
    free = refine(skewed.groups, seed=skewed.K)
    held = refine(skewed.groups, seed=free, fixed_skew=0.0)
    assert held.rms_px > 1.5 * free.rms_px  # a real skew of 2 px cannot be absorbed


def test_the_jacobian_computed_in_chunks_of_observations_is_the_whole_one(monkeypatch):
    scene = paper_scene(2, 0.5, groups=4)
    observations = refine_module._as_observations(scene.groups)
    layout = refine_module._Layout(observations, True)
    x = refine_module.initial_parameters(observations, refine_module.fit_group_homographies(observations), scene.K, True)
    whole = refine_module._jacobian_blocks(x, layout)
    monkeypatch.setattr(refine_module, "JACOBIAN_CHUNK_OBSERVATIONS", 37)
    for chunked, expected in zip(refine_module._jacobian_blocks(x, layout), whole, strict=True):
        np.testing.assert_array_equal(chunked, expected)
