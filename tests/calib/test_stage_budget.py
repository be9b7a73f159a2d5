"""The stage's geometry and the error budget: what the calibration does when the stage is not
the ideal stage it was told of, and how much of that the budget predicts."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib import camera_matrix
from calib.camera import project
from calib.selfcal.budget import GEOMETRY_TERM, REPEATABILITY_TERM, ROTATION_TERM, StageUncertainty, error_budget
from calib.selfcal.refine import Observations, input_sensitivities, refine
from calib.selfcal.stage_geometry import StageGeometry, displacement_derivatives
from fakes.point_scene import simulate_motion_set
from fakes.stage_errors import StageErrors, observe

K = camera_matrix(1000.0, 1000.0, 0.2, 511.5, 511.5)


def angle_deg(a, b):
    return np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))


def test_the_axis_map_has_the_stated_squareness_and_scale():
    geometry = StageGeometry(squareness_rad=tuple(np.radians([0.1, -0.2, 0.05])), scale_error=(0.001, -0.002, 0.005))
    M = geometry.axis_map()
    x, y, z = M.T
    assert angle_deg(x, y) == pytest.approx(90 - 0.1, abs=1e-9)
    assert angle_deg(x, z) == pytest.approx(90 + 0.2, abs=1e-9)
    assert angle_deg(y, z) == pytest.approx(90 - 0.05, abs=1e-9)
    np.testing.assert_allclose(np.linalg.norm(M, axis=0), [1.001, 0.998, 1.005], rtol=1e-12)
    assert StageGeometry().is_ideal and not geometry.is_ideal
    np.testing.assert_allclose(geometry.true_displacements(np.array([[1.0, 2.0, 3.0]])), [M @ [1.0, 2.0, 3.0]])


def test_the_displacement_derivatives_are_the_axis_map_to_first_order():
    d = np.array([120.0, -80.0, 150.0])
    derivative = displacement_derivatives(d)
    for index in range(6):
        values = np.zeros(6)
        values[index] = 1e-6
        geometry = StageGeometry(squareness_rad=tuple(values[:3]), scale_error=tuple(values[3:]))
        np.testing.assert_allclose((geometry.axis_map() @ d - d) / 1e-6, derivative[:, index], atol=1e-3)


@pytest.fixture(scope="module")
def scene():
    return simulate_motion_set(K, (0, 0, 1023, 1023), 8, seed=3, points_per_group=60)


def exact_observations(scene):
    return [
        Observations(
            project(K, g.points_camera_mm),
            np.array([project(K, g.points_camera_mm - scene.stage_to_camera @ m) for m in g.moves_mm]),
            g.moves_mm,
        )
        for g in scene.groups
    ]


def test_the_sensitivities_predict_what_a_wrong_stage_and_a_turned_camera_do(scene):
    exact = exact_observations(scene)
    reference = refine(exact, seed=K)
    sensitivities = input_sensitivities(exact, reference, with_distortion=False)
    geometry = StageGeometry(squareness_rad=(np.radians(0.1), 0.0, 0.0), scale_error=(0.0, 0.0, 0.005))
    wrong = observe(scene, StageErrors(geometry=geometry), 0.0, np.random.default_rng(0))
    error = refine(wrong, seed=K).parameters() - reference.parameters()
    predicted = sum(
        np.einsum("kpi,ki->p", s, g.moves_mm @ geometry.axis_map().T - g.moves_mm) for s, g in zip(sensitivities.move, exact, strict=True)
    )
    assert np.max(np.abs(error)) > 1.0  # px: the wrong stage matters ...
    np.testing.assert_allclose(predicted, error, atol=0.02 * np.max(np.abs(error)))  # ... and the model says how much
    turn = np.radians([0.0, 0.01, 0.0])
    turned = [Observations(o.base_points, o.moved_points.copy(), o.moves_mm) for o in exact]
    group = scene.groups[2]
    turned[2].moved_points[1] = project(
        K, (group.points_camera_mm - scene.stage_to_camera @ group.moves_mm[1]) @ Rotation.from_rotvec(turn).as_matrix().T
    )
    error = refine(turned, seed=K).parameters() - reference.parameters()
    np.testing.assert_allclose(sensitivities.rotation[2][2] @ turn, error, atol=0.02 * np.max(np.abs(error)))


def test_the_budget_adds_independent_terms_that_scale_with_their_stated_sigma(scene):
    rng = np.random.default_rng(1)
    groups = observe(scene, StageErrors(), 0.1, rng)
    solution = refine(groups, seed=K)
    stated = StageUncertainty((np.radians(0.05),) * 3, (0.0005,) * 3, repeatability_mm=0.01, rotation_rad=np.radians(0.001))
    budget = error_budget(groups, solution, False, stated)
    doubled = error_budget(groups, solution, False, StageUncertainty((np.radians(0.1),) * 3, (0.001,) * 3, 0.02, np.radians(0.002)))
    for term in (GEOMETRY_TERM, REPEATABILITY_TERM, ROTATION_TERM):
        np.testing.assert_allclose(doubled.terms[term], 2 * budget.terms[term], rtol=1e-9)
        assert np.all(budget.terms[term] > 0)
    np.testing.assert_allclose(budget.statistical, [solution.std[n] for n in budget.names])
    np.testing.assert_allclose(budget.total**2, budget.statistical**2 + budget.systematic**2, rtol=1e-9)
    assert np.all(budget.systematic**2 >= budget.terms[GEOMETRY_TERM] ** 2 - 1e-15)
    none = error_budget(groups, solution, False, StageUncertainty((0.0,) * 3, (0.0,) * 3, 0.0, 0.0))
    np.testing.assert_allclose(none.total, none.statistical)
