"""Paper 002's closed-form chain on exact synthetic wand data."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.errors import CalibrationError, SingularConfigurationError
from calib.geometry.two_view import skew_matrix
from calib.wand.closed_form import focal_from_semi_calibrated, semi_calibrated, solve_for_principal_points

BAR_MM = 750.6
F_PX = 1200.0  # 12 mm lens, 10 um pixels (paper 002, section 5)


def look_at(centre, target):
    """World-to-camera rotation of a camera at ``centre`` looking at ``target`` (y down)."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.array([x, np.cross(z, x), z])


def stereo_rig(right_target=(300.0, 150.0, 3500.0), right_height=120.0):
    """Left camera at the origin looking along z; right camera 2.6 m to the side, a little
    higher, converging (its axis passes near, not through, the left one)."""
    K_left = np.array([[F_PX, 0, 250.3], [0, F_PX, 260.1], [0, 0, 1]])
    K_right = np.array([[F_PX, 0, 262.7], [0, F_PX, 249.4], [0, 0, 1]])
    centre_right = np.array([2600.0, right_height, 300.0])
    R_world_right = look_at(centre_right, right_target)
    R = R_world_right  # left frame = world frame
    T = -R @ centre_right
    return K_left, K_right, R, T


def wand_views(K_left, K_right, R, T, count=60, seed=0):
    rng = np.random.default_rng(seed)
    offsets = np.array([0.0, 2.0 / 3.0, 1.0]) * BAR_MM  # A, B, C with AB = 2 BC
    left, right = [], []
    for _ in range(count):
        centre = rng.uniform([-300, -300, 3000], [900, 300, 4200])
        direction = Rotation.random(random_state=rng.integers(2**32)).apply([1.0, 0.0, 0.0])
        markers = centre + (offsets - BAR_MM / 2)[:, None] * direction
        for K, points, out in ((K_left, markers, left), (K_right, markers @ R.T + T, right)):
            pixels = points @ K.T
            out.append(pixels[:, :2] / pixels[:, 2:3])
    return np.array(left), np.array(right)


def test_focal_length_from_the_semi_calibrated_fundamental_matrix_matches_the_truth():
    rng = np.random.default_rng(1)
    for _ in range(20):
        f = rng.uniform(400, 3000)
        R = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix()
        T = rng.normal(size=3)
        K = np.diag([f, f, 1.0])
        F = np.linalg.inv(K).T @ skew_matrix(T) @ R @ np.linalg.inv(K)
        assert focal_from_semi_calibrated(semi_calibrated(F, (0, 0), (0, 0))) == pytest.approx(f, rel=1e-8)


def test_exact_wand_views_give_focal_length_pose_and_scale():
    K_left, K_right, R, T = stereo_rig()
    left, right = wand_views(K_left, K_right, R, T)
    solution = solve_for_principal_points(left, right, K_left[:2, 2], K_right[:2, 2], BAR_MM)
    np.testing.assert_allclose(solution.K_left, K_left, rtol=1e-6)
    np.testing.assert_allclose(solution.K_right, K_right, rtol=1e-6)
    np.testing.assert_allclose(solution.R, R, atol=1e-6)  # OpenCV fits F in single precision
    np.testing.assert_allclose(solution.T, T, rtol=1e-6)
    np.testing.assert_allclose(solution.bar_lengths_mm, BAR_MM, rtol=1e-6)
    assert solution.cost < 1e-4


def test_intersecting_optical_axes_still_give_the_focal_length_from_the_quadratic():
    K_left, K_right, R, T = stereo_rig(right_target=(0.0, 0.0, 3500.0), right_height=0.0)
    left, right = wand_views(K_left, K_right, R, T, seed=2)
    solution = solve_for_principal_points(left, right, K_left[:2, 2], K_right[:2, 2], BAR_MM)
    assert solution.K_left[0, 0] == pytest.approx(F_PX, rel=1e-6)


def test_wrong_principal_points_cost_more():
    K_left, K_right, R, T = stereo_rig()
    left, right = wand_views(K_left, K_right, R, T)
    true = solve_for_principal_points(left, right, K_left[:2, 2], K_right[:2, 2], BAR_MM).cost
    wrong = solve_for_principal_points(left, right, K_left[:2, 2] + [15, -10], K_right[:2, 2] + [-12, 8], BAR_MM).cost
    assert wrong > 100 * max(true, 1e-9)


def test_a_symmetric_rig_is_sturms_singular_case_and_is_named():
    # Optical axes meeting at a point equidistant from both cameras.
    K = np.array([[F_PX, 0, 256.0], [0, F_PX, 256.0], [0, 0, 1]])
    meeting = np.array([1300.0, 0.0, 3500.0])
    R = look_at(np.array([2600.0, 0.0, 0.0]), meeting) @ look_at(np.zeros(3), meeting).T
    left_rotation = look_at(np.zeros(3), meeting)
    T = -R @ (left_rotation @ np.array([2600.0, 0.0, 0.0]))
    F = np.linalg.inv(K).T @ skew_matrix(T) @ R @ np.linalg.inv(K)
    with pytest.raises(SingularConfigurationError, match="Sturm's singular case"):
        focal_from_semi_calibrated(semi_calibrated(F, K[:2, 2], K[:2, 2]))


def test_the_evolution_strategy_is_reproducible_and_lowers_the_cost():
    from calib.wand.evolution import EvolutionSettings, evolve_principal_points

    K_left, K_right, R, T = stereo_rig()
    left, right = wand_views(K_left, K_right, R, T, count=80)
    settings = EvolutionSettings(seed=3, generations=40)
    first = evolve_principal_points(left, right, BAR_MM, (512, 512), (512, 512), settings)
    again = evolve_principal_points(left, right, BAR_MM, (512, 512), (512, 512), settings)
    np.testing.assert_array_equal(first.principal_left, again.principal_left)  # seeded: reproducible
    assert first.history[-1] < first.history[0]
    assert np.all(np.abs(np.concatenate([first.principal_left, first.principal_right]) - 256) <= 2 * settings.max_offset_px + 20)
    assert first.solution.K_left[0, 0] == pytest.approx(F_PX, rel=0.05)


def test_the_bundle_adjustment_recovers_the_rig_from_a_rough_start_under_noise():
    from calib.wand.adjust import adjust
    from calib.wand.closed_form import WandSolution

    K_left, K_right, R, T = stereo_rig()
    left, right = wand_views(K_left, K_right, R, T, count=120, seed=5)
    rng = np.random.default_rng(6)
    noisy_left = left + rng.normal(0, 0.1, left.shape)
    noisy_right = right + rng.normal(0, 0.1, right.shape)
    rough = WandSolution(
        K_left + np.array([[8, 0, 4], [0, 8, -3], [0, 0, 0]]),
        K_right + np.array([[8, 0, -5], [0, 8, 2], [0, 0, 0]]),
        Rotation.from_rotvec([0.003, -0.002, 0.001]).as_matrix() @ R,
        T * 1.004,
        1.0,
        np.array([]),
        0.0,
    )
    result = adjust(noisy_left, noisy_right, BAR_MM, rough)
    for estimate, truth, name in ((result.K_left, K_left, "left"), (result.K_right, K_right, "right")):
        error = np.array(
            [estimate[0, 0] - truth[0, 0], estimate[1, 1] - truth[1, 1], estimate[0, 2] - truth[0, 2], estimate[1, 2] - truth[1, 2]]
        )
        std = np.array([result.std[f"{name}.{n}"] for n in ("fu", "fv", "u0", "v0")])
        assert np.all(np.abs(error) < 5 * std + 1e-9), (name, error, std)
    np.testing.assert_allclose(result.T, T, rtol=2e-3)
    assert result.b_fraction == pytest.approx(2 / 3, abs=1e-3)
    assert 0.08 < result.rms_px < 0.16


def test_the_public_calibrate_gives_the_rig_and_an_honest_wand_score():
    from calib.wand.calibration import calibrate

    K_left, K_right, R, T = stereo_rig()
    left, right = wand_views(K_left, K_right, R, T, count=100, seed=8)
    rng = np.random.default_rng(9)
    left, right = left + rng.normal(0, 0.05, left.shape), right + rng.normal(0, 0.05, right.shape)
    left[3, 1] = np.nan  # a dropped marker: the frame still serves the bundle adjustment
    result = calibrate([left, right], BAR_MM, [(512, 512), (512, 512)], seed=1)
    assert result.method == "ba" and result.frames_used == 100
    np.testing.assert_allclose(result.K[0][0, 0], F_PX, rtol=1e-3)
    np.testing.assert_array_equal(result.R[0], np.eye(3))  # camera 0 is the reference frame
    np.testing.assert_array_equal(result.T[0], np.zeros(3))
    # With a 24-degree field of view the principal points and T are the loosest parameters:
    # judge them by their own reported 1-sigma.
    t_std = np.array([result.std[n] for n in ("tx", "ty", "tz")])
    assert np.all(np.abs(result.T[1] - T) < 5 * t_std)
    assert np.abs(result.K[0][:2, 2] - K_left[:2, 2]).max() < 5 * max(result.std["left.u0"], result.std["left.v0"])
    assert 0 < result.wand_score < 0.05
    with pytest.raises(ValueError, match="must all be"):
        calibrate([left[:, :2], right], BAR_MM, [(512, 512), (512, 512)])
    with pytest.raises(CalibrationError, match="the wand calibrates a camera pair; got 3 views, give two"):
        calibrate([left, right, right], BAR_MM, [(512, 512)] * 3)
