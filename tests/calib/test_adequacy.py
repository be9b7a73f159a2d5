"""The lens-adequacy check names a radial pattern the lens model leaves, and stays silent on
residuals that are noise."""

import numpy as np

from calib.selfcal.adequacy import lens_adequacy


def points(count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1024.0, (count, 2))


def test_noise_alone_is_adequate_whatever_its_size():
    rng = np.random.default_rng(1)
    for noise in (0.01, 0.3):
        observed = points(12000, 2)
        check = lens_adequacy(observed, rng.normal(0.0, noise, observed.shape), (511.5, 511.5))
        assert check.adequate and check.warning("k1 k2 p1 p2") is None and check.p_value > 1e-3
        assert check.dof == 8 and np.all(np.diff(check.radius_px) > 0)


def test_a_radial_pattern_the_model_left_is_named():
    rng = np.random.default_rng(3)
    observed = points(12000, 4)
    offset = observed - (511.5, 511.5)
    radius = np.linalg.norm(offset, axis=1)
    r = radius / 724.0
    pattern = 0.4 * (r**6 - 1.6 * r**4 + 0.6 * r**2)  # what an r^6 term leaves after k1 and k2 took their share
    residual = offset / radius[:, None] * pattern[:, None] + rng.normal(0.0, 0.02, observed.shape)
    check = lens_adequacy(observed, residual, (511.5, 511.5))
    said = check.warning("k1 k2 p1 p2")
    assert not check.adequate and said is not None and said.startswith("the lens needs more than k1 k2 p1 p2: the residuals'")
    # The same pattern, too small to matter beside noise ten times larger, is not named.
    noisy = offset / radius[:, None] * (0.02 * pattern)[:, None] + rng.normal(0.0, 0.2, observed.shape)
    assert lens_adequacy(observed, noisy, (511.5, 511.5)).adequate


def test_a_pattern_that_turns_with_the_direction_is_named_where_no_ring_shows_it():
    rng = np.random.default_rng(5)
    observed = points(12000, 6)
    offset = observed - (511.5, 511.5)
    r2 = np.sum((offset / 724.0) ** 2, axis=1)
    # A thin prism (s1, s3): the image shifted along x and y by amounts growing with r^2, the
    # same on opposite sides of the centre; its radial part averages to zero around each ring.
    residual = np.column_stack([0.05 * r2, 0.04 * r2]) + rng.normal(0.0, 0.02, observed.shape)
    check = lens_adequacy(observed, residual, (511.5, 511.5))
    assert check.radially_adequate and not check.azimuthally_adequate and not check.adequate
    assert check.azimuth_dof == 16 and check.azimuth_mean_px.shape == (8, 2)
    said = check.warning("k1 k2 p1 p2 k3")
    assert said is not None and "turn with the direction" in said and "thin-prism" in said
    # Noise alone turns with nothing.
    quiet = lens_adequacy(observed, rng.normal(0.0, 0.02, observed.shape), (511.5, 511.5))
    assert quiet.azimuthally_adequate and quiet.azimuth_p_value > 1e-3
