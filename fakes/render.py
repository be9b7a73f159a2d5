"""The renderer: what the camera would see of the world's planes at a stage position.

Inverse mapping: every pixel's ideal ray (lens distortion undone once per camera and
cached) is mapped onto each plane by one 3x3 matrix per plane and frame. Noise textures are
sampled from a mip pyramid at the level matching the pixel footprint, blended between the
two nearest levels (trilinear filtering, a prefiltered area integral), so fine texture does
not alias; the checkerboard is evaluated analytically with box-filtered edges. Then the
photometry (``fakes.world.Photometry``): exposure and flicker, defocus (uniform, or following
the depth of what each pixel sees), vignetting and the mechanical roll-off, dust on the
sensor, shot and read noise, hot pixels, quantisation, MJPEG.
"""

from __future__ import annotations

import cv2
import numpy as np

from fakes.texture import NoisePyramid, checkerboard_albedo, noise_pyramid
from fakes.world import CheckerboardTexture, Plane, World, WorldCamera

# Footprints, depth signs and coverage vary slowly across the image: they are decided on a
# coarse grid of this pitch (pixels) and interpolated, which halves the frame time.
_FOOTPRINT_PITCH = 16


def ideal_rays(camera: WorldCamera) -> np.ndarray:
    """(H, W, 2) float32 ideal normalised coordinates (x / z, y / z) of every pixel centre,
    through the calibration core's own lens model (``calib.camera``)."""
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(np.float64)
    return camera.model.rays(np.stack([u, v], axis=-1)).astype(np.float32)


def plane_map(plane: Plane, rotation: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, float]:
    """(M, n . (p0 - c)) for one plane seen from the camera pose (R, centre).

    M (3, 3) maps an ideal ray (x, y, 1) to homogeneous plane coordinates (mm, origin at the
    plane's centre). The depth of the hit along the ray is (n . (p0 - c)) / (M[2] . (x, y, 1)),
    positive when the plane is in front of the camera.
    """
    axes = plane.axes
    normal_cam, x_cam, y_cam = rotation @ axes[2], rotation @ axes[0], rotation @ axes[1]
    offset = centre - np.asarray(plane.center_mm, float)
    along_normal = float(-axes[2] @ offset)
    M = np.array(
        [
            (axes[0] @ offset) * normal_cam + along_normal * x_cam,
            (axes[1] @ offset) * normal_cam + along_normal * y_cam,
            normal_cam,
        ]
    )
    return M, along_normal


class Renderer:
    """Renders a world; caches what depends only on the camera and the textures."""

    def __init__(self, world: World) -> None:
        self._camera: WorldCamera | None = None
        self._pyramids: dict[str, tuple[tuple, NoisePyramid]] = {}
        self._rng = np.random.default_rng(world.seed)
        self._field_key: tuple | None = None
        self._field: np.ndarray | float = 1.0
        self._hot_key: tuple | None = None
        self._hot: np.ndarray | None = None
        self._prepare(world)

    def _prepare(self, world: World) -> None:
        if self._camera != world.camera:
            self._camera = world.camera.model_copy()
            self._rays = ideal_rays(world.camera)
            height, width = world.camera.height_px, world.camera.width_px
            rows = np.minimum(np.arange(0, height + _FOOTPRINT_PITCH, _FOOTPRINT_PITCH), height - 1)
            cols = np.minimum(np.arange(0, width + _FOOTPRINT_PITCH, _FOOTPRINT_PITCH), width - 1)
            self._coarse_rays = np.concatenate([self._rays[rows][:, cols].astype(np.float64), np.ones((len(rows), len(cols), 1))], axis=-1)
            # Pixel (x, y) sits at coarse coordinate (x, y) / pitch (the last sample is clamped).
            xs = np.minimum(np.arange(width, dtype=np.float32) / _FOOTPRINT_PITCH, len(cols) - 1)
            ys = np.minimum(np.arange(height, dtype=np.float32) / _FOOTPRINT_PITCH, len(rows) - 1)
            self._upsample_x, self._upsample_y = np.meshgrid(xs, ys)
            x, y = self._rays[..., 0], self._rays[..., 1]
            self._cos4 = (1.0 / (1.0 + x * x + y * y) ** 2).astype(np.float32)
        for plane in world.planes:
            if isinstance(plane.texture, CheckerboardTexture):
                continue
            key = (plane.texture.model_dump_json(), plane.size_mm)
            cached = self._pyramids.get(plane.name)
            if cached is None or cached[0] != key:
                self._pyramids[plane.name] = (key, noise_pyramid(*key))

    def albedo(self, world: World, stage_position_mm: np.ndarray | None = None) -> np.ndarray:
        """(H, W) float32 scene albedo seen at the stage position (default: the world's)."""
        return self._scene(world, stage_position_mm, with_depth=False)[0]

    def _scene(self, world: World, stage_position_mm: np.ndarray | None, with_depth: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """(albedo, depth along the optical axis in mm or None): (H, W) float32 each."""
        self._prepare(world)
        rotation, centre = world.camera_pose(stage_position_mm)
        height, width = world.camera.height_px, world.camera.width_px
        image = np.full((height, width), world.photometry.background, np.float32)
        depth = np.full((height, width), _BACKGROUND_DEPTH_MM, np.float32) if with_depth else None
        # Painter's order: farthest plane first, so nearer planes cover it.
        distances = [np.linalg.norm(np.asarray(p.center_mm) - centre) for p in world.planes]
        for index in np.argsort(distances)[::-1]:
            shaded = self._shade_plane(world.planes[int(index)], rotation, centre, with_depth)
            if shaded is None:
                continue
            coverage, value, plane_depth = shaded
            if coverage is None:
                image = value
                depth = plane_depth
            else:
                image += coverage * (value - image)
                if depth is not None and plane_depth is not None:
                    depth += coverage * (plane_depth - depth)
        return image, depth

    def _upsample(self, coarse: np.ndarray) -> np.ndarray:
        """Coarse-grid values (rows, cols) interpolated to every pixel: (H, W) float32."""
        return cv2.remap(np.ascontiguousarray(coarse, dtype=np.float32), self._upsample_x, self._upsample_y, cv2.INTER_LINEAR)

    def _shade_plane(
        self, plane: Plane, rotation: np.ndarray, centre: np.ndarray, with_depth: bool = False
    ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None] | None:
        """None when the plane is out of view, else (coverage, albedo, depth in mm when asked
        for); coverage None means the plane fills the whole image."""
        M, along_normal = plane_map(plane, rotation, centre)
        coarse_h = self._coarse_rays @ M.T
        coarse_depth = along_normal * coarse_h[..., 2]
        if not np.any(coarse_depth > 0):
            return None
        depth = None
        if with_depth:
            with np.errstate(divide="ignore", invalid="ignore"):
                hit = np.where(coarse_depth > 0, along_normal / coarse_h[..., 2], _BACKGROUND_DEPTH_MM)
            depth = self._upsample(np.minimum(hit, _BACKGROUND_DEPTH_MM))
        with np.errstate(divide="ignore", invalid="ignore"):
            coarse_coords = coarse_h[..., :2] / coarse_h[..., 2:3]
        # Extent (mm) of one pixel along the plane's x and y: |dX/du| + |dX/dv|.
        extent = np.abs(np.gradient(coarse_coords, axis=1)) + np.abs(np.gradient(coarse_coords, axis=0))
        extent = np.nan_to_num(extent / _FOOTPRINT_PITCH, nan=1e6, posinf=1e6, neginf=1e6)
        half = np.array(plane.size_mm) / 2.0
        margin = half - np.abs(np.nan_to_num(coarse_coords, nan=np.inf)) - 2 * _FOOTPRINT_PITCH * extent
        fills_view = bool(np.all(coarse_depth > 0) and np.all(margin > 0))
        height, width = self._rays.shape[:2]
        rays = self._rays.reshape(-1, 1, 2)
        if isinstance(plane.texture, CheckerboardTexture):
            coords = cv2.perspectiveTransform(rays, M).reshape(height, width, 2)
            footprint_x, footprint_y = self._upsample(extent[..., 0]), self._upsample(extent[..., 1])
            value = checkerboard_albedo(plane.texture, coords[..., 0], coords[..., 1], footprint_x, footprint_y)
        else:
            pyramid = self._pyramids[plane.name][1]
            texel = pyramid.texel_mm
            to_texels = np.array([[1.0, 0.0, half[0] - 0.5 * texel], [0.0, 1.0, half[1] - 0.5 * texel], [0.0, 0.0, texel]]) / texel
            texel_map = cv2.perspectiveTransform(rays, to_texels @ M).reshape(height, width, 2)
            # k pyrDown steps blur by sigma ~ 0.58 * 2^k texels, a box filter of width w by
            # 0.29 w: the level that matches a footprint of w texels is log2(w) - 1 (measured
            # against an 8x supersampled, area-averaged render: 7% RMS of the texture's
            # contrast, against 25% at log2(w) and 58% for point sampling).
            level = self._upsample(np.log2(np.maximum(extent.max(axis=-1) / texel, 1e-6)) - 1.0)
            value = _trilinear(pyramid, texel_map, level)
            if fills_view:
                return None, value, depth
            coords = (texel_map + 0.5) * np.float32(texel) - half.astype(np.float32)
            footprint_x, footprint_y = self._upsample(extent[..., 0]), self._upsample(extent[..., 1])
        if fills_view:
            return None, value, depth
        w = M[2, 0] * self._rays[..., 0] + M[2, 1] * self._rays[..., 1] + M[2, 2]
        coverage = (
            np.clip((half[0] - np.abs(coords[..., 0])) / np.maximum(footprint_x, 1e-6) + 0.5, 0, 1)
            * np.clip((half[1] - np.abs(coords[..., 1])) / np.maximum(footprint_y, 1e-6) + 0.5, 0, 1)
            * ((along_normal * w) > 0)
        ).astype(np.float32)
        return coverage, value, depth

    def render(self, world: World, stage_position_mm: np.ndarray | None = None, noise: bool = True) -> np.ndarray:
        """The camera's image at the stage position (default: the world's): uint8 or uint16 (H, W),
        the photometry in the order ``fakes.world.Photometry`` gives."""
        photometry = world.photometry
        follows_depth = photometry.focus_mm is not None and photometry.blur_px_per_dioptre > 0
        signal, depth = self._scene(world, stage_position_mm, with_depth=follows_depth)
        exposure = photometry.exposure
        if photometry.flicker > 0:
            exposure *= max(0.0, 1.0 + photometry.flicker * float(self._rng.standard_normal()))
        if exposure != 1.0:
            signal *= np.float32(exposure)
        if depth is not None and photometry.focus_mm is not None:
            circle = photometry.blur_px_per_dioptre * np.abs(1000.0 / np.maximum(depth, 1.0) - 1000.0 / photometry.focus_mm)
            signal = _blurred_by(signal, np.hypot(circle / 4.0, photometry.defocus_px))  # a disc of diameter c: 1-sigma c / 4
        elif photometry.defocus_px > 0:
            signal = cv2.GaussianBlur(signal, (0, 0), photometry.defocus_px)
        signal *= self._sensor_field(world)
        if noise and (photometry.read_noise > 0 or photometry.shot_noise):
            gaussian = self._rng.standard_normal(signal.shape, dtype=np.float32)
            if photometry.shot_noise:
                std = np.sqrt(np.maximum(signal, 0) * np.float32(1.0 / photometry.full_well_e) + np.float32(photometry.read_noise**2))
                signal = signal + std * gaussian
            else:
                signal = signal + np.float32(photometry.read_noise) * gaussian
        hot = self._hot_pixels(world)
        if hot is not None:
            signal[hot] = 1.0
        return _quantised(signal, photometry.bit_depth, photometry.jpeg_quality)

    def _sensor_field(self, world: World) -> np.ndarray | float:
        """What the lens and the sensor's window put over every frame: vignetting (cos^4 and
        the mechanical roll-off) and the dust's shadows; 1.0 when there is none."""
        photometry, camera = world.photometry, world.camera
        key = (
            camera.model_dump_json(),
            photometry.vignetting,
            photometry.roll_off,
            photometry.roll_off_start,
            photometry.dust_spots,
            photometry.dust_depth,
            world.seed,
        )
        if self._field_key == key:
            return self._field
        field: np.ndarray | float = 1.0
        if photometry.vignetting > 0:
            field = field * (1.0 - np.float32(photometry.vignetting) * (1.0 - self._cos4))
        if photometry.roll_off > 0:
            v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(np.float32)
            radius = np.hypot(u - camera.u0, v - camera.v0) / (0.5 * np.hypot(camera.width_px, camera.height_px))
            t = np.clip((radius - photometry.roll_off_start) / (1.0 - photometry.roll_off_start), 0.0, 1.0)
            field = field * (1.0 - np.float32(photometry.roll_off) * t * t * (3.0 - 2.0 * t))
        if photometry.dust_spots > 0:
            field = field * dust_shadows(camera.width_px, camera.height_px, photometry.dust_spots, photometry.dust_depth, world.seed)
        self._field_key, self._field = key, field
        return field

    def _hot_pixels(self, world: World) -> np.ndarray | None:
        """The (H, W) mask of pixels stuck at full scale, the same in every frame (a sensor's)."""
        share, camera = world.photometry.hot_pixels, world.camera
        if share <= 0:
            return None
        key = (share, camera.width_px, camera.height_px, world.seed)
        if self._hot_key != key:
            rng = np.random.default_rng([world.seed, 0x407])
            mask = np.zeros((camera.height_px, camera.width_px), bool)
            count = max(1, round(share * mask.size))
            mask.flat[rng.choice(mask.size, count, replace=False)] = True
            self._hot_key, self._hot = key, mask
        return self._hot


# Where no plane is, for the depth that defocus follows: far enough to be at infinity.
_BACKGROUND_DEPTH_MM = 1e7
# The Gaussian blurs a depth-following defocus blends between (1-sigma, pixels).
_BLUR_LEVELS_PX = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)


def _blurred_by(signal: np.ndarray, sigma_px: np.ndarray) -> np.ndarray:
    """``signal`` blurred by a Gaussian whose 1-sigma changes across the image (``sigma_px``,
    (H, W)): blurs at fixed levels around the range needed, blended linearly per pixel."""
    sigma = np.clip(sigma_px, 0.0, _BLUR_LEVELS_PX[-1]).astype(np.float32)
    levels = np.array(_BLUR_LEVELS_PX, np.float32)
    low = max(0, int(np.searchsorted(levels, float(sigma.min()), side="right")) - 1)
    high = min(len(levels) - 1, int(np.searchsorted(levels, float(sigma.max()), side="left")))
    result = np.zeros_like(signal)
    for k in range(low, high + 1):
        below = levels[k - 1] if k > 0 else levels[0] - 1.0
        above = levels[k + 1] if k + 1 < len(levels) else levels[-1] + 1.0
        rising = np.clip((sigma - below) / (levels[k] - below), 0.0, 1.0)
        falling = np.clip((above - sigma) / (above - levels[k]), 0.0, 1.0)
        weight = np.minimum(rising, falling)
        if not np.any(weight > 0):
            continue
        blurred = signal if levels[k] == 0 else cv2.GaussianBlur(signal, (0, 0), float(levels[k]))
        result += weight * blurred
    return result


def dust_shadows(width: int, height: int, spots: int, depth: float, seed: int) -> np.ndarray:
    """(H, W) float32 transmission of dust on the sensor's window: soft dark blobs, 3-15 px
    1-sigma, each darkening its centre by 30-100 % of ``depth``, placed from ``seed``."""
    rng = np.random.default_rng([seed, 0xD057])
    transmission = np.ones((height, width), np.float32)
    for _ in range(spots):
        x, y = rng.uniform(0, width), rng.uniform(0, height)
        sigma = rng.uniform(3.0, 15.0)
        strength = depth * rng.uniform(0.3, 1.0)
        half = int(np.ceil(4 * sigma))
        left, right = max(0, int(x) - half), min(width, int(x) + half + 1)
        top, bottom = max(0, int(y) - half), min(height, int(y) + half + 1)
        if left >= right or top >= bottom:
            continue
        v, u = np.mgrid[top:bottom, left:right].astype(np.float32)
        transmission[top:bottom, left:right] *= 1.0 - np.float32(strength) * np.exp(
            -((u - x) ** 2 + (v - y) ** 2) / np.float32(2 * sigma * sigma)
        )
    return transmission


def _quantised(signal: np.ndarray, bit_depth: int, jpeg_quality: int | None) -> np.ndarray:
    """Counts: 8-bit, or 16-bit images carrying ``bit_depth`` bits MSB-aligned; with
    ``jpeg_quality``, those counts' top 8 bits through MJPEG."""
    full_scale = float(2**bit_depth - 1)
    scaled = signal * np.float32(full_scale) + np.float32(0.5)
    np.clip(scaled, 0, full_scale, out=scaled)
    if bit_depth == 8 and jpeg_quality is None:
        return scaled.astype(np.uint8)
    counts = scaled.astype(np.uint16)
    if jpeg_quality is None:
        return (counts << np.uint16(16 - bit_depth)).astype(np.uint16)
    eight_bit = (counts >> np.uint16(bit_depth - 8)).astype(np.uint8)
    ok, encoded = cv2.imencode(".jpg", eight_bit, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    assert ok  # encoding a valid 8-bit image does not fail
    decoded = cv2.imdecode(encoded, cv2.IMREAD_GRAYSCALE)
    assert decoded is not None  # what imencode wrote decodes
    return np.asarray(decoded, np.uint8)


def _trilinear(pyramid: NoisePyramid, texel_map: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Bilinear lookups on the pyramid levels around each pixel's level, blended linearly."""
    top = len(pyramid.levels) - 1
    level = np.clip(level, 0.0, float(top))
    lowest = int(np.floor(level.min()))
    highest = max(int(np.ceil(level.max())), lowest)
    result: np.ndarray | None = None
    for k in range(lowest, highest + 1):
        weight = np.maximum(np.float32(0.0), np.float32(1.0) - np.abs(level - np.float32(k)))
        # pyrDown keeps even samples: level-0 coordinate x sits at x / 2^k on level k.
        coordinates = texel_map if k == 0 else texel_map * np.float32(0.5**k)
        sampled = cv2.remap(pyramid.levels[k], coordinates, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        result = weight * sampled if result is None else result + weight * sampled
    assert result is not None  # the range holds at least one level
    return result
