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


def test_a_frame_divided_by_its_local_mean_loses_a_smooth_field_and_keeps_a_shift():
    # What the flat-field fit leaves wrong is smooth: after the local normalisation a texture
    # under a 5 % gradient tracks against its unshaded self as if there were none.
    import cv2

    from calib.selfcal.tracking import LK_CRITERIA, LK_WINDOW, locally_normalised

    rng = np.random.default_rng(4)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (300, 300)).astype(np.float32), (0, 0), 2.0)
    texture = cv2.normalize(texture, None, 20, 235, cv2.NORM_MINMAX)
    shifted = cv2.warpAffine(texture, np.float32([[1, 0, 0.3], [0, 1, -0.2]]), (300, 300), flags=cv2.INTER_CUBIC)
    shade = np.linspace(0.95, 1.0, 300, dtype=np.float32)[None, :]  # a field the fit got 5 % wrong across
    base, moved = texture.astype(np.uint8), np.clip(shifted * shade, 0, 255).astype(np.uint8)
    points = np.array([[x, y] for x in range(60, 241, 30) for y in range(60, 241, 30)], np.float32).reshape(-1, 1, 2)

    def tracked(first, second):
        found, status, _ = cv2.calcOpticalFlowPyrLK(first, second, points, None, winSize=LK_WINDOW, maxLevel=0, criteria=LK_CRITERIA)
        assert status.all()
        return (found - points).reshape(-1, 2)

    # What tracking the unshaded pair gives (Lucas-Kanade's own error on this texture included).
    unshaded = tracked(locally_normalised(base), locally_normalised(shifted.astype(np.uint8)))
    shaded = tracked(base, moved)
    normalised = tracked(locally_normalised(base), locally_normalised(moved))
    assert np.abs(normalised - unshaded).max() < 0.012  # the 8-bit rounding of the shaded frame
    assert np.abs(normalised - unshaded).mean() < np.abs(shaded - unshaded).mean() / 3  # the field's own bias, gone
