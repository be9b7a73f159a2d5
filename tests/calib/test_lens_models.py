"""The lens models of calib.camera project as OpenCV's own functions do (cv2.projectPoints
for the radial-tangential family with its rational and thin-prism terms, cv2.fisheye for
Kannala-Brandt), and undo their own projection; the renderer's world camera carries them."""

import cv2
import numpy as np
import pytest

from calib.camera import CameraModel, camera_matrix

K = camera_matrix(820.0, 815.0, 0.0, 640.3, 401.7)  # OpenCV's projection has no skew to compare with
LENSES = {
    "k1 k2 p1 p2": ("opencv", [-0.21, 0.05, 0.0007, -0.0004]),
    "k1 k2 p1 p2 k3 (wide)": ("opencv", [-0.28, 0.09, 0.0003, 0.0002, -0.015]),
    "rational (8)": ("opencv", [-0.31, 0.12, 0.0005, -0.0003, 0.01, 0.05, 0.02, 0.004]),
    "thin prism (12)": ("opencv", [-0.25, 0.07, 0.0004, -0.0002, 0.0, 0.02, 0.0, 0.0, 0.001, -0.0002, -0.0008, 0.0001]),
    "fisheye": ("fisheye", [0.06, -0.012, 0.003, -0.0005]),
}


def camera_points(count: int, half_angle_deg: float) -> np.ndarray:
    rng = np.random.default_rng(3)
    theta = np.radians(rng.uniform(0.0, half_angle_deg, count))
    azimuth = rng.uniform(0.0, 2 * np.pi, count)
    direction = np.column_stack([np.sin(theta) * np.cos(azimuth), np.sin(theta) * np.sin(azimuth), np.cos(theta)])
    return direction * rng.uniform(500.0, 3000.0, count)[:, None]


@pytest.mark.parametrize("name", list(LENSES))
def test_every_lens_model_projects_as_opencv_does_and_undoes_its_projection(name):
    lens_model, coefficients = LENSES[name]
    model = CameraModel(K, np.asarray(coefficients), (1280, 800), lens_model=lens_model)
    points = camera_points(400, 70.0 if lens_model == "fisheye" else 35.0)
    if lens_model == "fisheye":
        reference, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, model.lens_coefficients)
    else:
        reference, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, model.lens_coefficients)
    pixels = model.project(points)
    np.testing.assert_allclose(pixels, reference.reshape(-1, 2), atol=1e-8)
    rays = model.rays(pixels)
    np.testing.assert_allclose(rays, points[:, :2] / points[:, 2:], atol=1e-9)


def test_a_lens_model_given_the_wrong_coefficients_is_refused_by_name():
    with pytest.raises(ValueError, match="the fisheye lens model takes 4 coefficients"):
        CameraModel(K, np.zeros(5), (1280, 800), lens_model="fisheye")
    with pytest.raises(ValueError, match="the opencv lens model takes up to 12 coefficients"):
        CameraModel(K, np.zeros(14), (1280, 800))
    with pytest.raises(ValueError, match="lens_model must be one of opencv, fisheye"):
        CameraModel(K, np.zeros(4), (1280, 800), lens_model="splined")


def test_the_world_camera_renders_through_a_fisheye_lens():
    from fakes.render import ideal_rays
    from fakes.world import WorldCamera

    camera = WorldCamera(
        width_px=320, height_px=240, fu=145.0, fv=145.0, u0=159.5, v0=119.5, distortion=LENSES["fisheye"][1], lens_model="fisheye"
    )
    rays = ideal_rays(camera)
    # A 150-degree diagonal: the corners' rays are far off the axis, past what a pinhole of this f would see.
    corner_angle = np.degrees(np.arctan(np.hypot(*rays[0, 0])))
    assert np.all(np.isfinite(rays)) and 70.0 < corner_angle < 80.0, corner_angle
    np.testing.assert_allclose(camera.model.project(np.append(rays[0, 0], 1.0)), [0.0, 0.0], atol=1e-3)  # float32 rays
    with pytest.raises(ValueError, match="a fisheye lens takes 4 distortion coefficients, got 5"):
        WorldCamera(width_px=320, height_px=240, fu=90.0, fv=90.0, u0=159.5, v0=119.5, lens_model="fisheye")
