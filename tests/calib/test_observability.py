import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib import DegenerateMotionError, observability
from fakes.point_scene import random_orthogonal_directions

AXES = np.eye(3)
AXIS_PAIRS = [AXES[[0, 1]], AXES[[1, 2]], AXES[[2, 0]]]
DIAGONAL_PAIRS = [np.array([[1, 1, 0], [1, -1, 0]]), np.array([[0, 1, 1], [0, 1, -1]])]


def test_stage_axes_alone_give_rank_three():
    report = observability(AXIS_PAIRS * 3)
    assert report.rank == 3
    assert report.figure < 1e-12
    assert report.missing_groups == 2
    with pytest.raises(DegenerateMotionError, match=r"only 3 of the 5.*stage's own axes"):
        report.require()


def test_two_diagonal_pairs_on_top_of_the_axes_reach_rank_five():
    report = observability(AXIS_PAIRS + DIAGONAL_PAIRS)
    assert report.rank == 5
    assert report.figure > 0.1
    assert report.require() is report


def test_an_xy_only_stage_is_degenerate_whatever_it_does():
    rng = np.random.default_rng(0)
    groups = []
    for angle in rng.uniform(0, np.pi, 10):
        groups.append([[np.cos(angle), np.sin(angle), 0], [-np.sin(angle), np.cos(angle), 0]])
    report = observability(groups)
    assert report.rank < 5
    with pytest.raises(DegenerateMotionError, match="one plane"):
        report.require()


def test_moves_within_five_degrees_of_a_plane_are_refused_as_nearly_degenerate():
    rng = np.random.default_rng(1)
    groups = []
    for angle in rng.uniform(0, np.pi, 8):
        axis = np.append(rng.normal(size=2), 0.0)
        tilt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, 5)))
        groups.append(tilt.apply([[np.cos(angle), np.sin(angle), 0], [-np.sin(angle), np.cos(angle), 0]]))
    report = observability(groups)
    assert report.rank == 5
    assert report.figure < 0.01
    with pytest.raises(DegenerateMotionError, match=r"nearly degenerate.*one plane"):
        report.require()


def test_well_spread_random_groups_are_accepted_and_the_figure_ignores_the_mount():
    rng = np.random.default_rng(2)
    groups = [random_orthogonal_directions(rng) * rng.uniform(50, 200) for _ in range(8)]
    report = observability(groups)
    assert report.figure > 0.1
    mount = Rotation.random(random_state=3)
    rotated = observability([mount.apply(g) for g in groups])
    assert rotated.figure == pytest.approx(report.figure, rel=1e-9)


def test_groups_of_three_count_three_pairs_each():
    rng = np.random.default_rng(4)
    report = observability([random_orthogonal_directions(rng, 3) for _ in range(2)])
    assert report.pair_count == 6
    assert report.rank == 5


def test_non_orthogonal_translations_are_rejected_naming_the_group():
    groups = [*AXIS_PAIRS, np.array([[1.0, 0.0, 0.0], [0.1, 1.0, 0.0]])]
    with pytest.raises(ValueError, match=r"group 4 are 84.29 degrees from orthogonal"):
        observability(groups)
    with pytest.raises(ValueError, match="group 1 has a zero-length translation"):
        observability([np.zeros((2, 3))])


def test_too_few_pairs_say_how_many_groups_to_add():
    with pytest.raises(DegenerateMotionError, match="add 3 more independent groups"):
        observability(DIAGONAL_PAIRS).require()
