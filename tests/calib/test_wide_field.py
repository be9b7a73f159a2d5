"""The field-of-view search tells a fisheye from the lenses OpenCV's model holds, and the seed
lens's view carries points back to the frame exactly."""

import numpy as np
import pytest

from calib import calibrate_sequence
from calib.camera import distort_fisheye
from calib.selfcal import tracking
from calib.selfcal.wide_field import FISHEYE_FROM_DEG, search_field, seed_lens
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import WorldCamera, default_world

SIZE = (640, 512)
# 150 degrees on the diagonal of 640x512 (Kannala-Brandt, f = 313).
FISHEYE = WorldCamera(
    width_px=640,
    height_px=512,
    fu=313.0,
    fv=313.0,
    skew=0.0,
    u0=319.5,
    v0=255.5,
    distortion=(0.02, -0.005, 0.001, 0.0),
    lens_model="fisheye",
)


def first_group(camera: WorldCamera):
    world = default_world(3)
    world.camera = camera
    frames = render_sequence(world, random_translation_groups(1, seed=np.random.default_rng(3)))
    return tracking.describe(frames[0].image), [tracking.describe(f.image) for f in frames[1:]]


def opencv_camera(distortion):
    return WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.0, u0=319.5, v0=255.5, distortion=distortion)


@pytest.mark.parametrize(
    ("lens", "camera", "fisheye"),
    [
        (
            "150-degree fisheye",
            FISHEYE,
            True,
        ),
        ("wide, k1 -0.28", opencv_camera((-0.28, 0.09, 0.0, 0.0, -0.015)), False),
        ("narrow, k1 -0.05", opencv_camera((-0.05, 0.01, 0.0, 0.0)), False),
    ],
)
def test_the_field_search_finds_a_fisheye_and_only_a_fisheye(lens, camera, fisheye):
    search = search_field(*first_group(camera), SIZE)
    assert search.fisheye is fisheye, (lens, search)
    if fisheye:
        # The rendered lens reaches 410 px / 313 px = 75 degrees from the axis to the corner.
        assert abs(search.half_angle_deg - 75.0) < 4.0 and search.half_angle_deg >= FISHEYE_FROM_DEG
        assert search.equidistant_error_px * 2 <= search.pinhole_error_px
    else:
        assert search.half_angle_deg < FISHEYE_FROM_DEG


def test_the_seed_lens_view_shows_each_frame_point_where_to_frame_says():
    camera = WorldCamera(
        width_px=640, height_px=512, fu=313.0, fv=313.0, skew=0.0, u0=319.5, v0=255.5, distortion=(0.0, 0.0, 0.0, 0.0), lens_model="fisheye"
    )
    lens = seed_lens(search_field(*first_group(camera), SIZE), SIZE)
    frame = np.zeros((512, 640), np.float32)
    spot = np.array([560.0, 90.0])  # far off the axis, where the view stretches most
    frame[int(spot[1]), int(spot[0])] = 1.0
    view = lens.view(frame)
    found = np.array(np.unravel_index(int(np.argmax(view)), view.shape)[::-1], float)
    assert np.linalg.norm(lens.to_frame(found) - spot) < 1.5
    # to_frame is the equidistant lens through the two cameras' K.
    rays = (found - lens.view_K[:2, 2]) / np.diag(lens.view_K)[:2]
    expected = distort_fisheye(rays, np.zeros(4)) * lens.frame_K[0, 0] + lens.frame_K[:2, 2]
    np.testing.assert_allclose(lens.to_frame(found), expected, atol=1e-9)


def test_a_lens_model_the_calibration_does_not_know_is_refused_by_name():
    with pytest.raises(ValueError, match="'fisheye' or 'auto', not 'kannala'"):
        calibrate_sequence(render_sequence(default_world(0), random_translation_groups(1)), with_distortion="kannala")


def test_a_fisheye_held_to_opencvs_model_is_refused_by_name_with_the_fix():
    from calib import DegenerateMotionError

    world = default_world(3)
    world.camera = FISHEYE
    frames = render_sequence(world, random_translation_groups(6, seed=np.random.default_rng(3)))
    with pytest.raises(DegenerateMotionError, match=r'the lens looks like a fisheye .* lens_model = "fisheye" or "auto"'):
        calibrate_sequence(frames, with_distortion=5)
