import cv2
import numpy as np
import pytest

from calib.geometry.homography import fit_homography, transfer
from calib.selfcal.linear import translation_homography
from drivers.camera import Camera
from fakes.camera import FakeCamera
from fakes.point_scene import project
from fakes.render import Renderer
from fakes.world import CheckerboardTexture, NoiseTexture, Photometry, Plane, World, WorldCamera, default_world

QUIET = Photometry(read_noise=0.0, shot_noise=False)


def board_world(distortion=(0.0,) * 5, skew=0.0):
    camera = WorldCamera(width_px=1280, height_px=960, fu=1100.0, fv=1095.0, skew=skew, u0=641.3, v0=478.2, distortion=distortion)
    board = CheckerboardTexture(square_mm=40.0, columns=12, rows=9)
    plane = Plane(name="board", center_mm=(30.0, -20.0, 900.0), rotation_deg=(15.0, -25.0, 5.0), size_mm=(560.0, 440.0), texture=board)
    return World(camera=camera, planes=[plane], photometry=QUIET)


def projected_corners(world):
    plane = world.planes[0]
    local = plane.texture.inner_corners_mm()
    points = np.asarray(plane.center_mm) + local[:, :1] * plane.axes[0] + local[:, 1:] * plane.axes[1]
    rotation, centre = world.camera_pose()
    return project(world.camera.K, (points - centre) @ rotation.T, np.asarray(world.camera.distortion))


@pytest.mark.parametrize(
    "distortion, skew", [((0.0,) * 5, 0.0), ((-0.12, 0.05, 0.001, -0.0007, 0.0), 0.0), ((-0.05, 0.0, 0.0, 0.0, 0.0), 1.5)]
)
def test_rendered_corners_land_where_the_projection_model_puts_them(distortion, skew):
    world = board_world(distortion, skew)
    image = Renderer(world).render(world, noise=False)
    found, corners = cv2.findChessboardCorners(image, (11, 8))
    assert found
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    corners = cv2.cornerSubPix(image, corners, (7, 7), (-1, -1), criteria).reshape(-1, 2)
    expected = projected_corners(world)
    if np.linalg.norm(corners[0] - expected[0]) > 5:
        corners = corners[::-1]
    error = corners - expected
    # cornerSubPix itself scatters by about 0.04 px on ideal images (measured: the error in
    # its own pixels stays constant when the same scene is rendered 2x and 4x larger).
    assert np.sqrt(np.mean(error**2)) < 0.05
    assert np.abs(error).max() < 0.12
    assert np.all(np.abs(error.mean(axis=0)) < 0.01)


def true_homography(world, delta_mm):
    rotation, centre = world.camera_pose((0.0, 0.0, 0.0))
    plane = world.planes[0]
    normal = rotation @ plane.axes[2]
    distance = normal @ (rotation @ (np.asarray(plane.center_mm) - centre))
    return translation_homography(world.camera.K, -rotation @ np.asarray(delta_mm, float), normal, distance)


def test_moving_the_stage_moves_the_texture_by_the_translation_homography():
    world = default_world(seed=3)
    world.photometry = QUIET
    renderer = Renderer(world)
    base = renderer.render(world, (0.0, 0.0, 0.0), noise=False)
    for delta in ([150.0, 0.0, 0.0], [0.0, 0.0, 200.0], [100.0, -120.0, -150.0]):
        moved = renderer.render(world, delta, noise=False)
        H = true_homography(world, delta)
        corners = cv2.goodFeaturesToTrack(base, 500, 0.01, 15).astype(np.float32)
        warped = cv2.warpPerspective(moved, H, base.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        tracked, status, _ = cv2.calcOpticalFlowPyrLK(base, warped, corners, None, winSize=(21, 21), maxLevel=1)
        residual = (tracked - corners).reshape(-1, 2)[status.ravel() == 1]
        residual = residual[np.linalg.norm(residual, axis=1) < 1.0]
        assert len(residual) > 300
        # With the true homography the warped moved frame is the base frame again.
        assert np.median(np.linalg.norm(residual, axis=1)) < 0.03
        assert np.all(np.abs(residual.mean(axis=0)) < 0.005)
        wrong = true_homography(world, np.asarray(delta) * 1.01)
        assert np.abs(transfer(wrong, corners.reshape(-1, 2)) - transfer(H, corners.reshape(-1, 2))).max() > 0.3


def test_fine_texture_far_away_does_not_alias():
    # Reference: the same view rendered 4x larger and area-averaged down (a true box filter).
    texture = NoiseTexture(seed=1, texel_mm=0.5, finest_mm=1.0)
    plane = Plane(name="wall", center_mm=(0.0, 0.0, 4000.0), rotation_deg=(0.0, 30.0, 0.0), size_mm=(3000.0, 3000.0), texture=texture)

    def render(scale):
        camera = WorldCamera(
            width_px=256 * scale,
            height_px=256 * scale,
            fu=400.0 * scale,
            fv=400.0 * scale,
            u0=127.5 * scale + (scale - 1) / 2,
            v0=127.5 * scale + (scale - 1) / 2,
        )
        world = World(camera=camera, planes=[plane], photometry=QUIET)
        return Renderer(world).albedo(world)

    reference = cv2.resize(render(8), (256, 256), interpolation=cv2.INTER_AREA)
    rendered = render(1)
    # A pixel here spans 20 texels: point sampling would be noise, the mip pyramid is not.
    assert np.sqrt(np.mean((rendered - reference) ** 2)) < 0.1 * reference.std()


def test_photometry_noise_bit_depth_and_saturation():
    world = default_world(seed=2)
    world.photometry = Photometry(bit_depth=16, read_noise=0.01, shot_noise=False)
    renderer = Renderer(world)
    first, second = renderer.render(world), renderer.render(world)
    assert first.dtype == np.uint16
    difference = first.astype(float) - second.astype(float)
    assert np.std(difference) / 65535 == pytest.approx(0.01 * np.sqrt(2), rel=0.03)
    world.photometry = Photometry(exposure=3.0, read_noise=0.0, shot_noise=False)
    bright = Renderer(world).render(world)
    assert bright.dtype == np.uint8 and np.mean(bright == 255) > 0.3


def test_vignetting_darkens_the_corners_and_defocus_blurs():
    world = default_world(seed=5)
    world.photometry = Photometry(read_noise=0.0, shot_noise=False)
    renderer = Renderer(world)
    plain = renderer.render(world).astype(float)
    world.photometry = Photometry(read_noise=0.0, shot_noise=False, vignetting=1.0)
    vignetted = renderer.render(world).astype(float)
    assert vignetted[:100, :100].mean() < 0.8 * plain[:100, :100].mean()
    assert vignetted[462:562, 462:562].mean() > 0.97 * plain[462:562, 462:562].mean()
    world.photometry = Photometry(read_noise=0.0, shot_noise=False, defocus_px=3.0)
    blurred = renderer.render(world).astype(float)
    assert cv2.Laplacian(blurred, cv2.CV_64F).var() < 0.2 * cv2.Laplacian(plain, cv2.CV_64F).var()


def test_the_fake_camera_renders_where_the_stage_is():
    world = default_world(seed=6)
    with FakeCamera(world) as camera:
        assert isinstance(camera, Camera)
        first = camera.grab()
        world.stage_position_mm = (50.0, 0.0, 0.0)
        second = camera.grab()
    assert first.metadata["stage_position_mm"] == (0.0, 0.0, 0.0)
    assert second.metadata["stage_position_mm"] == (50.0, 0.0, 0.0)
    assert second.metadata["frame_index"] == 1 and second.timestamp_s >= first.timestamp_s
    fit = fit_homography(*_matched(first.image, second.image), robust=True)
    # 50 mm sideways at about 1 m with f = 1000 px shifts the texture by about 50 px.
    assert 35 < abs(fit.H[0, 2] / fit.H[2, 2]) < 65
    with pytest.raises(RuntimeError, match="closed"):
        camera.grab()


def _matched(a, b):
    sift = cv2.SIFT_create(nfeatures=500)
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    matches = [m for m, n in cv2.BFMatcher().knnMatch(da, db, k=2) if m.distance < 0.7 * n.distance]
    return np.array([ka[m.queryIdx].pt for m in matches]), np.array([kb[m.trainIdx].pt for m in matches])
