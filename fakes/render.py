"""The renderer: what the camera would see of the world's planes at a stage position.

Inverse mapping: every pixel's ideal ray (lens distortion undone once per camera and
cached) is mapped onto each plane by one 3x3 matrix per plane and frame. Noise textures are
sampled from a mip pyramid at the level matching the pixel footprint, blended between the
two nearest levels (trilinear filtering, a prefiltered area integral), so fine texture does
not alias; the checkerboard is evaluated analytically with box-filtered edges. Then the
photometry: vignetting, exposure, optional defocus blur, shot and read noise, quantisation.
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
        self._prepare(world)
        rotation, centre = world.camera_pose(stage_position_mm)
        height, width = world.camera.height_px, world.camera.width_px
        image = np.full((height, width), world.photometry.background, np.float32)
        # Painter's order: farthest plane first, so nearer planes cover it.
        distances = [np.linalg.norm(np.asarray(p.center_mm) - centre) for p in world.planes]
        for index in np.argsort(distances)[::-1]:
            shaded = self._shade_plane(world.planes[int(index)], rotation, centre)
            if shaded is None:
                continue
            coverage, value = shaded
            if coverage is None:
                image = value
            else:
                image += coverage * (value - image)
        return image

    def _upsample(self, coarse: np.ndarray) -> np.ndarray:
        """Coarse-grid values (rows, cols) interpolated to every pixel: (H, W) float32."""
        return cv2.remap(np.ascontiguousarray(coarse, dtype=np.float32), self._upsample_x, self._upsample_y, cv2.INTER_LINEAR)

    def _shade_plane(self, plane: Plane, rotation: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray | None, np.ndarray] | None:
        """None when the plane is out of view, else (coverage, albedo); coverage None means
        the plane fills the whole image."""
        M, along_normal = plane_map(plane, rotation, centre)
        coarse_h = self._coarse_rays @ M.T
        coarse_depth = along_normal * coarse_h[..., 2]
        if not np.any(coarse_depth > 0):
            return None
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
                return None, value
            coords = (texel_map + 0.5) * np.float32(texel) - half.astype(np.float32)
            footprint_x, footprint_y = self._upsample(extent[..., 0]), self._upsample(extent[..., 1])
        if fills_view:
            return None, value
        w = M[2, 0] * self._rays[..., 0] + M[2, 1] * self._rays[..., 1] + M[2, 2]
        coverage = (
            np.clip((half[0] - np.abs(coords[..., 0])) / np.maximum(footprint_x, 1e-6) + 0.5, 0, 1)
            * np.clip((half[1] - np.abs(coords[..., 1])) / np.maximum(footprint_y, 1e-6) + 0.5, 0, 1)
            * ((along_normal * w) > 0)
        ).astype(np.float32)
        return coverage, value

    def render(self, world: World, stage_position_mm: np.ndarray | None = None, noise: bool = True) -> np.ndarray:
        """The camera's image at the stage position (default: the world's): uint8 or uint16 (H, W)."""
        photometry = world.photometry
        signal = self.albedo(world, stage_position_mm)
        if photometry.exposure != 1.0:
            signal *= np.float32(photometry.exposure)
        if photometry.vignetting > 0:
            signal *= 1.0 - np.float32(photometry.vignetting) * (1.0 - self._cos4)
        if photometry.defocus_px > 0:
            signal = cv2.GaussianBlur(signal, (0, 0), photometry.defocus_px)
        if noise and (photometry.read_noise > 0 or photometry.shot_noise):
            gaussian = self._rng.standard_normal(signal.shape, dtype=np.float32)
            if photometry.shot_noise:
                std = np.sqrt(np.maximum(signal, 0) * np.float32(1.0 / photometry.full_well_e) + np.float32(photometry.read_noise**2))
                signal = signal + std * gaussian
            else:
                signal = signal + np.float32(photometry.read_noise) * gaussian
        full_scale = 65535.0 if photometry.bit_depth == 16 else 255.0
        scaled = signal * np.float32(full_scale) + np.float32(0.5)
        np.clip(scaled, 0, full_scale, out=scaled)
        return scaled.astype(np.uint16 if photometry.bit_depth == 16 else np.uint8)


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
