"""What the renderer's photometry adds, each effect measured on rendered frames: the field
fixed to the sensor (vignetting, roll-off, dust), per-frame flicker, defocus that follows
depth, hot pixels, the sensor's bit depth and MJPEG."""

import numpy as np

from fakes.render import Renderer
from fakes.world import Photometry, WorldCamera, default_world

CAMERA = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
QUIET = {"read_noise": 0.0, "shot_noise": False, "bit_depth": 16}


def world_with(**photometry):
    world = default_world(3)
    world.camera = CAMERA
    world.photometry = Photometry(**{**QUIET, **photometry})
    return world


def rendered(world, position=(0.0, 0.0, 0.0), renderer=None):
    return (renderer or Renderer(world)).render(world, np.asarray(position, float), noise=False).astype(float)


def ratio_to_plain(**photometry):
    """The frame with the effect over the frame without it (what the effect multiplied by)."""
    plain, affected = rendered(world_with()), rendered(world_with(**photometry))
    return affected / np.maximum(plain, 1.0)


def test_vignetting_and_the_roll_off_darken_the_corners_as_stated():
    ratio = ratio_to_plain(vignetting=0.5, roll_off=0.25)
    cos4 = 1.0 / (1.0 + (159.5 / 320.0) ** 2 + (127.5 / 320.0) ** 2) ** 2  # the corner pixel's ray
    assert abs(ratio[0, 0] - (1 - 0.5 * (1 - cos4)) * 0.75) < 0.01  # the roll-off is all there at the corner
    assert abs(ratio[128, 160] - 1.0) < 0.002  # the centre is untouched


def test_dust_is_fixed_to_the_sensor_not_the_scene():
    plain, dusty = world_with(), world_with(dust_spots=6, dust_depth=0.5)
    renderers = Renderer(plain), Renderer(dusty)
    shadows = []
    for position in ((0.0, 0.0, 0.0), (40.0, -30.0, 20.0)):
        shadows.append(rendered(dusty, position, renderers[1]) / np.maximum(rendered(plain, position, renderers[0]), 1.0))
    assert np.allclose(shadows[0], shadows[1], atol=0.01)  # the same wherever the stage is
    assert 0.5 <= shadows[0].min() < 0.9 and np.median(shadows[0]) > 0.999


def test_flicker_changes_each_frame_by_its_stated_share():
    world = world_with(flicker=0.04)
    renderer = Renderer(world)
    means = [rendered(world, renderer=renderer).mean() for _ in range(60)]
    assert 0.03 < np.std(means) / np.mean(means) < 0.05


def test_defocus_follows_depth():
    def sharpness(focus_mm):
        image = rendered(world_with(focus_mm=focus_mm, blur_px_per_dioptre=6.0))
        return float(np.mean(np.abs(np.diff(image, axis=1))))

    # The wall is about 1 m away: in focus at 1 m, blurred when focused at 0.4 m or 5 m.
    in_focus, near, far = sharpness(1000.0), sharpness(400.0), sharpness(5000.0)
    assert in_focus > 1.3 * near and in_focus > 1.1 * far
    assert abs(in_focus - float(np.mean(np.abs(np.diff(rendered(world_with()), axis=1))))) / in_focus < 0.1


def test_hot_pixels_are_the_same_pixels_in_every_frame():
    world = world_with(hot_pixels=0.001, exposure=0.5)
    renderer = Renderer(world)
    first = renderer.render(world, noise=False) == 65535
    second = renderer.render(world, np.array([30.0, 0.0, 0.0]), noise=False) == 65535
    assert first.sum() >= round(0.001 * first.size) and np.array_equal(first, second)


def test_a_ten_bit_sensor_is_delivered_msb_aligned_and_mjpeg_as_eight_bit():
    ten = Renderer(world_with(bit_depth=10)).render(world_with(bit_depth=10), noise=False)
    assert ten.dtype == np.uint16 and np.all(ten % 64 == 0) and ten.max() > 32768
    compressed = world_with(bit_depth=10, jpeg_quality=85)
    image = Renderer(compressed).render(compressed, noise=False)
    exact = (ten >> 8).astype(float)
    assert image.dtype == np.uint8 and 0.3 < np.sqrt(np.mean((image - exact) ** 2)) < 12.0
