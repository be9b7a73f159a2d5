"""A sequence whose exposure changes from frame to frame (a lamp flickering on the mains,
auto-exposure) calibrates as one whose exposure is steady: each moved frame's brightness is
matched to its base frame's before Lucas-Kanade, which assumes it constant."""

import numpy as np
import pytest

from calib import calibrate_sequence
from calib.selfcal import tracking
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import Photometry, WorldCamera, default_world


def calibrated(flicker: float):
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    world.photometry = Photometry(exposure=0.85, flicker=flicker)
    frames = render_sequence(world, random_translation_groups(6, seed=np.random.default_rng(2)))
    return calibrate_sequence(frames, with_distortion=True)


@pytest.fixture(scope="module")
def steady():
    return calibrated(0.0)


def test_flicker_leaves_the_residuals_and_the_estimate_as_a_steady_exposure_does(steady):
    flickering = calibrated(0.05)
    assert flickering.frames_rejected == 0
    assert flickering.refined.rms_px < 1.3 * steady.refined.rms_px
    difference = flickering.refined.parameters() - steady.refined.parameters()
    sigma = np.array([steady.refined.std[n] for n in ("fu", "fv", "skew", "u0", "v0")])
    assert np.all(np.abs(difference) < 3 * sigma)


def test_without_matching_the_brightness_flicker_shows_in_the_residuals(steady, monkeypatch):
    monkeypatch.setattr(tracking, "MATCHED_GAIN", 10.0)
    assert calibrated(0.05).refined.rms_px > 1.5 * steady.refined.rms_px
