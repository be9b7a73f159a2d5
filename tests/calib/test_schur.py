import numpy as np
from scipy.optimize import least_squares

from calib import camera_matrix
from calib.selfcal import refine as refine_module
from calib.selfcal.schur import BlockStructure, BlockSystem, levenberg_marquardt
from fakes.point_scene import simulate_motion_set


def _problem(seed=3, with_distortion=True):
    truth = camera_matrix(1000.0, 1000.0, 0.2, 0.0, 0.0)
    scene = simulate_motion_set(truth, (-512.0, -512.0, 512.0, 512.0), 5, seed=seed, noise_px=0.5, points_per_group=30)
    observations = refine_module._as_observations(scene.groups)
    layout = refine_module._Layout(observations, with_distortion)
    homographies = refine_module.fit_group_homographies(observations)
    wrong = camera_matrix(1030.0, 985.0, 2.0, 12.0, -9.0)
    x0 = refine_module.initial_parameters(observations, homographies, wrong, with_distortion)
    structure = BlockStructure(layout.group, layout.point, len(observations), int(layout.point_offsets[-1]))
    return layout, x0, structure


def test_schur_levenberg_marquardt_reaches_the_minimum_scipy_finds():
    layout, x0, structure = _problem()
    ours = levenberg_marquardt(
        lambda x: refine_module._residuals(x, layout), lambda x: refine_module._jacobian_blocks(x, layout), x0, structure
    )
    reference = least_squares(
        refine_module._residuals, x0, jac=refine_module._jacobian, args=(layout,), method="trf", x_scale="jac",
        xtol=1e-12, ftol=1e-12, gtol=1e-12, tr_options={"atol": 1e-14, "btol": 1e-14},
    )  # fmt: skip
    assert ours.residuals @ ours.residuals <= (reference.fun @ reference.fun) * (1 + 1e-9)
    np.testing.assert_allclose(ours.x[:5], reference.x[:5], rtol=0, atol=1e-6)


def test_stopping_on_a_step_small_in_sigmas_saves_evaluations_and_not_accuracy():
    layout, x0, structure = _problem()

    def solve(**options):
        return levenberg_marquardt(
            lambda x: refine_module._residuals(x, layout), lambda x: refine_module._jacobian_blocks(x, layout), x0, structure, **options
        )

    tight, early = solve(), solve(converged_step_sigmas=0.1)
    assert early.evaluations < tight.evaluations
    early.system.factor_with(0.0)
    dof = len(early.residuals) - len(early.x)
    sigma = np.sqrt(np.diag(early.system.covariance(float(early.residuals @ early.residuals) / dof, 5)))
    assert np.all(np.abs(early.x[:5] - tight.x[:5]) < 0.01 * sigma)


def test_a_converged_solve_builds_no_jacobian_only_to_confirm_and_its_covariance_is_the_solutions():
    layout, x0, structure = _problem()
    jacobians = []

    def jacobian_blocks(x):
        jacobians.append(x.copy())
        return refine_module._jacobian_blocks(x, layout)

    result = levenberg_marquardt(lambda x: refine_module._residuals(x, layout), jacobian_blocks, x0, structure, converged_step_sigmas=0.1)
    assert len(jacobians) < result.evaluations
    assert not np.array_equal(jacobians[-1], result.x)
    dof = len(result.residuals) - len(result.x)
    variance = float(result.residuals @ result.residuals) / dof
    result.system.factor_with(0.0)
    at_solution = BlockSystem(structure, refine_module._jacobian_blocks(result.x, layout), result.residuals)
    at_solution.factor_with(0.0)
    covariance, expected = result.system.covariance(variance, 9), at_solution.covariance(variance, 9)
    sigma = np.sqrt(np.diag(expected))
    np.testing.assert_allclose(np.sqrt(np.diag(covariance)), sigma, rtol=1e-3)
    np.testing.assert_allclose(covariance / np.outer(sigma, sigma), expected / np.outer(sigma, sigma), atol=1e-3)


def test_the_block_system_solves_the_damped_normal_equations_and_inverts_the_full_ones():
    layout, x0, structure = _problem(seed=4, with_distortion=False)
    jacobian = refine_module._jacobian(x0, layout)
    residuals = refine_module._residuals(x0, layout)
    system = BlockSystem(structure, refine_module._jacobian_blocks(x0, layout), residuals)
    system.factor_with(0.01)
    scaled = jacobian.toarray() / system.column_norms
    np.testing.assert_allclose(system.gradient, scaled.T @ residuals, rtol=1e-9, atol=1e-12)
    normal = scaled.T @ scaled + 0.01 * np.eye(scaled.shape[1])
    right = np.random.default_rng(0).normal(size=scaled.shape[1])
    np.testing.assert_allclose(system.solve_scaled(right), np.linalg.solve(normal, right), rtol=1e-7, atol=1e-10)
    system.factor_with(0.0)
    dense = jacobian.toarray()
    expected = np.linalg.inv(dense.T @ dense)[:5, :5]
    np.testing.assert_allclose(system.covariance(1.0, 5), expected, rtol=1e-6)


def test_the_influence_of_inputs_is_the_least_squares_fit_of_the_jacobian_to_them():
    layout, x0, structure = _problem(seed=5, with_distortion=True)
    blocks = refine_module._jacobian_blocks(x0, layout)
    system = BlockSystem(structure, blocks, np.zeros(2 * len(layout.point)))
    system.factor_with(0.0)
    rng = np.random.default_rng(1)
    derivatives = rng.normal(size=(len(layout.point), 2, 3))
    column_block = rng.integers(0, 4, size=len(layout.point))
    dense_inputs = np.zeros((2 * len(layout.point), 12))
    for observation, block in enumerate(column_block):
        dense_inputs[2 * observation : 2 * observation + 2, 3 * block : 3 * block + 3] = derivatives[observation]
    expected = np.linalg.lstsq(refine_module._jacobian(x0, layout).toarray(), dense_inputs, rcond=None)[0][:9]
    np.testing.assert_allclose(
        system.influence(blocks, derivatives, column_block, 4, 9), expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max()
    )
