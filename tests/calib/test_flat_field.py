"""Vignetting is measured from the tracks and divided out before the frames are tracked
again: a texture moving under a brightness field fixed to the sensor no longer biases the
principal point, and frames without one are tracked as they were."""

import numpy as np
import pytest

from calib import calibrate_sequence
from calib.selfcal.flat_field import TrackedGroup, measure_sensor_field
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import Photometry, WorldCamera, default_world


def cos4_field(width, height, focal_px):
    y, x = np.mgrid[0:height, 0:width].astype(float)
    r2 = ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / focal_px**2
    return 1.0 / (1.0 + r2) ** 2


def test_the_field_and_each_frames_gain_come_from_the_tracks_whatever_the_texture():
    import cv2

    rng = np.random.default_rng(3)
    width, height, margin = 320, 240, 20
    texture = cv2.GaussianBlur(rng.random((height + 2 * margin, width + 2 * margin)), (0, 0), 2.0)
    texture = 0.2 + 0.6 * (texture - texture.min()) / np.ptp(texture)
    field = cos4_field(width, height, 300.0)

    def seen(shift_px, gain=1.0):  # the scene moved by shift_px (x, y) across the sensor
        left, top = margin - int(shift_px[0]), margin - int(shift_px[1])
        scene = texture[top : top + height, left : left + width]
        return np.clip(255 * gain * scene * field, 0, 255).astype(np.uint8)

    shifts = [(-7, 5), (6, 4), (-3, -8), (8, -6)]
    gains = [1.08, 0.95, 1.0, 1.03]
    base = seen((0, 0))
    moved = [seen(shift, gain) for shift, gain in zip(shifts, gains, strict=True)]
    points = np.column_stack([rng.uniform(30, width - 30, 600), rng.uniform(30, height - 30, 600)])
    tracked = np.stack([points + np.array(shift, float) for shift in shifts])
    group = TrackedGroup(lambda: base, points, [lambda image=image: image for image in moved], tracked)
    measured = measure_sensor_field([group], (width, height))
    assert measured is not None and measured.applied
    at_size = measured.at_size(width, height)
    relative = (at_size / at_size.mean()) / (field / field.mean())
    assert np.max(np.abs(relative[10:-10, 10:-10] - 1.0)) < 0.03  # within 3 % away from the frame's edge
    np.testing.assert_allclose(measured.gains, gains, rtol=0.01)


def rendered(vignetting, seed=1):
    world = default_world(seed)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=600.0, fv=600.0, skew=0.2, u0=319.5, v0=255.5)
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    world.photometry = Photometry(bit_depth=8, read_noise=0.01, shot_noise=True, full_well_e=20000.0, vignetting=vignetting)
    frames = render_sequence(world, random_translation_groups(6, seed=np.random.default_rng(seed)))
    return world.camera, calibrate_sequence(frames, with_distortion=True)


@pytest.mark.parametrize("vignetting", [0.0, 1.0])
def test_a_vignetted_camera_calibrates_as_well_as_one_without(vignetting):
    truth, result = rendered(vignetting)
    said = " ".join(result.messages)
    if vignetting:
        # cos^4 at the corner of a 640x512 frame seen at f = 600: 43 % darker
        corner = 1.0 / (1.0 + (319.5**2 + 255.5**2) / 600.0**2) ** 2
        darker = round(100 * (1 - corner))
        measured = int(said.split("vignetting measured from the tracks: ")[1].split(" %")[0])
        assert abs(measured - darker) <= 4, said
    else:
        assert "vignetting" not in said and result.sensor_field is not None and not result.sensor_field.applied, said
        assert "vignetting under 20 % (the tracks measure" in result.sensor_field.message()
    refined = result.refined
    for name in ("fu", "fv", "u0", "v0"):
        z = (getattr(refined, name) - getattr(truth, name)) / refined.std[name]
        assert abs(z) <= 3, f"{name} {z:.1f} sigma from the truth ({said})"
    assert refined.rms_px < 0.03, said
