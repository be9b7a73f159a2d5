import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from calib import DegenerateMotionError, camera_matrix, linear_intrinsics, observability, sigma_from_eigenvalues, sigma_from_minors
from calib.selfcal.linear import focus_of_expansion, translation_homography
from fakes.point_scene import random_orthogonal_directions, random_plane

IMAGE_SIZE = (1280, 1024)


def exact_groups(K, directions_per_group, rng, lengths=(100.0, 300.0)):
    """Exact homographies for the given camera-frame directions, each at an arbitrary scale."""
    groups = []
    for directions in directions_per_group:
        normal, distance = random_plane(rng, (800.0, 1200.0), 45.0)
        homographies = []
        for direction in directions:
            t = np.asarray(direction, float) / np.linalg.norm(direction) * rng.uniform(*lengths)
            homographies.append(translation_homography(K, t, normal, distance) * rng.uniform(-3, 3))
        groups.append(homographies)
    return groups


camera_parameters = st.tuples(
    st.floats(300, 3000),
    st.floats(0.8, 1.25),
    st.floats(-5, 5).filter(lambda s: abs(s) > 0.05),
    st.floats(500, 780),
    st.floats(400, 620),
)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(camera_parameters, st.integers(0, 2**31), st.sampled_from([2, 3]), st.integers(5, 12))
def test_noise_free_recovery_of_all_five_intrinsics(parameters, seed, group_size, group_count):
    f, aspect, skew, u0, v0 = parameters
    K = camera_matrix(f, f * aspect, skew, u0, v0)
    rng = np.random.default_rng(seed)
    directions = [random_orthogonal_directions(rng, group_size) for _ in range(group_count)]
    # Exactness is the point here, not conditioning: skip the erratic near-degenerate draws.
    assume(observability(directions).figure > 0.05)
    solution = linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE, max_condition=1e4)
    np.testing.assert_allclose(solution.parameters(), [f, f * aspect, skew, u0, v0], rtol=1e-6)
    assert solution.K[2, 2] == 1.0 and solution.K[1, 0] == 0.0


def test_two_groups_of_three_orthogonal_translations_suffice():
    # Paper 000, 3.2.1: two independent triples give six constraints (Ma's setting).
    K = camera_matrix(900.0, 950.0, 1.5, 610.0, 530.0)
    rng = np.random.default_rng(5)
    directions = [random_orthogonal_directions(rng, 3) for _ in range(2)]
    solution = linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)
    assert solution.pair_count == 6
    np.testing.assert_allclose(solution.K, K, rtol=1e-8, atol=1e-8)


def test_homography_convention_matches_an_explicit_projection():
    # Points X on the plane n.X = d, seen before and after the scene moves by t (X' = X + t).
    K = camera_matrix(1100.0, 1080.0, 0.7, 640.0, 500.0)
    normal = np.array([0.2, -0.1, 1.0])
    normal /= np.linalg.norm(normal)
    distance = 950.0
    t = np.array([120.0, -40.0, 60.0])
    rng = np.random.default_rng(0)
    in_plane = rng.uniform(-300, 300, size=(10, 2))
    basis = np.linalg.svd(normal[None])[2][1:]
    points = distance * normal + in_plane @ basis
    assert np.allclose(points @ normal, distance)

    def pixel(X):
        return np.array([K[0, 0] * X[0] / X[2] + K[0, 1] * X[1] / X[2] + K[0, 2], K[1, 1] * X[1] / X[2] + K[1, 2]])

    H = translation_homography(K, t, normal, distance)
    for X in points:
        base, moved = pixel(X), pixel(X + t)
        mapped = H @ np.append(base, 1.0)
        np.testing.assert_allclose(mapped[:2] / mapped[2], moved, atol=1e-9)


def test_sigma_from_minors_and_eigenvalues_agree_on_exact_homographies():
    K = camera_matrix(1000.0, 1000.0, 0.2, 0.0, 0.0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        normal, distance = random_plane(rng, (800, 1200), 45)
        scale = rng.uniform(-4, 4)
        H = scale * translation_homography(K, rng.uniform(-300, 300, 3), normal, distance)
        assert sigma_from_minors(H) == pytest.approx(scale, rel=1e-10)
        assert sigma_from_eigenvalues(H) == pytest.approx(scale, rel=1e-8)


def test_sigma_from_minors_is_batched():
    K = camera_matrix(800.0, 820.0, 0.0, 300.0, 200.0)
    rng = np.random.default_rng(2)
    normal, distance = random_plane(rng, (800, 1200), 30)
    scales = np.array([0.5, 2.0, -1.0])
    H = np.stack([s * translation_homography(K, rng.normal(size=3) * 100, normal, distance) for s in scales])
    np.testing.assert_allclose(sigma_from_minors(H), scales, rtol=1e-10)


def test_focus_of_expansion_is_the_image_of_the_translation():
    K = camera_matrix(1000.0, 990.0, 0.3, 620.0, 480.0)
    normal = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    t = np.array([50.0, 20.0, 200.0])
    e, a = focus_of_expansion(2.5 * translation_homography(K, t, normal, 1000.0))
    expected_e = K @ t / np.linalg.norm(K @ t)
    assert abs(abs(e @ expected_e) - 1) < 1e-12
    expected_a = np.linalg.inv(K).T @ normal
    assert abs(abs(a @ expected_a) / (np.linalg.norm(a) * np.linalg.norm(expected_a)) - 1) < 1e-12


def rotation_about(axis, angle):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle).as_matrix()


def test_all_translations_in_one_plane_are_refused_by_name():
    K = camera_matrix(1000.0, 1000.0, 0.2, 640.0, 512.0)
    rng = np.random.default_rng(3)
    tilt = rotation_about([1, 0.3, 0], 0.4)
    directions = []
    for angle in rng.uniform(0, np.pi, size=8):
        first = tilt @ [np.cos(angle), np.sin(angle), 0.0]
        second = tilt @ [-np.sin(angle), np.cos(angle), 0.0]
        directions.append([first, second])
    with pytest.raises(DegenerateMotionError, match=r"lie within 0.0 degrees of one plane") as raised:
        linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)
    assert raised.value.missing_groups >= 1


def test_a_translation_repeated_in_every_group_is_refused_by_name():
    K = camera_matrix(1000.0, 1000.0, 0.2, 640.0, 512.0)
    rng = np.random.default_rng(4)
    common = np.array([0.3, 0.5, 0.8])
    directions = []
    for _ in range(8):
        other = rng.normal(size=3)
        other -= common * (other @ common) / (common @ common)
        directions.append([common, other])
    with pytest.raises(DegenerateMotionError, match="every group contains the same translation direction"):
        linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)


def test_stage_axes_only_constrain_three_degrees_of_freedom():
    K = camera_matrix(1000.0, 1000.0, 0.2, 640.0, 512.0)
    rng = np.random.default_rng(5)
    mount = rotation_about([0.2, 1.0, 0.1], 0.3)
    axes = [mount @ axis for axis in np.eye(3)]
    directions = [[axes[0], axes[1]], [axes[1], axes[2]], [axes[2], axes[0]]] * 2
    with pytest.raises(DegenerateMotionError, match="only 3 of the 5") as raised:
        linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)
    assert "3 distinct translation directions" in str(raised.value)
    assert raised.value.missing_groups == 2


def test_a_repeated_group_is_named_with_its_twin():
    K = camera_matrix(1000.0, 1000.0, 0.2, 640.0, 512.0)
    rng = np.random.default_rng(6)
    directions = [random_orthogonal_directions(rng) for _ in range(5)]
    directions[3] = directions[1]
    with pytest.raises(DegenerateMotionError, match="groups 2 and 4 are coplanar") as raised:
        linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)
    assert "add at least 1 more group" in str(raised.value)


def test_fewer_than_five_pairs_say_how_many_groups_are_missing():
    K = camera_matrix(1000.0, 1000.0, 0.2, 640.0, 512.0)
    rng = np.random.default_rng(7)
    directions = [random_orthogonal_directions(rng) for _ in range(3)]
    with pytest.raises(DegenerateMotionError, match=r"3 orthogonal pairs given.*add 2 more independent groups"):
        linear_intrinsics(exact_groups(K, directions, rng), image_size=IMAGE_SIZE)


def test_malformed_groups_are_rejected_with_the_group_number():
    good = [np.eye(3), np.eye(3)]
    with pytest.raises(ValueError, match="group 2 must hold 2 or 3 homographies"):
        linear_intrinsics([good, [np.eye(3)]], image_size=IMAGE_SIZE)
    with pytest.raises(ValueError, match="group 1 has a homography with NaN"):
        linear_intrinsics([[np.full((3, 3), np.nan), np.eye(3)]], image_size=IMAGE_SIZE)
