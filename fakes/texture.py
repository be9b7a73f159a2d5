"""Procedural textures: seeded multi-scale noise (as a mip pyramid) and an analytic
checkerboard."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from fakes.world import CheckerboardTexture, NoiseTexture

MAX_TEXTURE_SIDE = 8192


class NoisePyramid:
    """The noise texture of a plane and its prefiltered half-resolution levels.

    Level 0 has one texel per ``texel_mm``; level k is ``cv2.pyrDown`` applied k times, so a
    level-0 coordinate x maps to x / 2^k on level k. Sampling the level whose texels match
    the pixel footprint is what keeps fine texture from aliasing.
    """

    def __init__(self, texture: NoiseTexture, size_mm: tuple[float, float]) -> None:
        width = int(np.ceil(size_mm[0] / texture.texel_mm))
        height = int(np.ceil(size_mm[1] / texture.texel_mm))
        if max(width, height) > MAX_TEXTURE_SIDE:
            raise ValueError(
                f"a {size_mm[0]:g} x {size_mm[1]:g} mm plane at {texture.texel_mm:g} mm per texel needs a"
                f" {width} x {height} texture (at most {MAX_TEXTURE_SIDE}); raise texel_mm or shrink the plane"
            )
        self.texel_mm = texture.texel_mm
        self.levels = [noise_albedo(texture, width, height)]
        while min(self.levels[-1].shape) > 16:
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        for level in self.levels:  # shared between renderers (noise_pyramid): never written
            level.flags.writeable = False


@functools.lru_cache(maxsize=2)
def noise_pyramid(texture_json: str, size_mm: tuple[float, float]) -> NoisePyramid:
    """The pyramid of a texture (as JSON) on a plane, made once per process for the last two
    asked for: a 3 m wall takes a second and 85 MB to build, and every fake camera opened
    (each CLI command, each test) would otherwise build it again."""
    return NoisePyramid(NoiseTexture.model_validate_json(texture_json), size_mm)


def noise_albedo(texture: NoiseTexture, width: int, height: int) -> np.ndarray:
    """(height, width) float32 albedo in (0.05, 0.95): octaves of cubic-interpolated random
    grids from ``finest_mm`` up to a quarter of the plane, equal amplitude per octave, then a
    tanh contrast stretch that turns smooth noise into blobs with sharp-ish edges."""
    rng = np.random.default_rng(texture.seed)
    total = np.zeros((height, width), np.float32)
    spacing_texels = texture.finest_mm / texture.texel_mm
    while spacing_texels < max(width, height) / 4:
        grid_w = int(np.ceil(width / spacing_texels)) + 3
        grid_h = int(np.ceil(height / spacing_texels)) + 3
        grid = rng.standard_normal((grid_h, grid_w)).astype(np.float32)
        upsampled = cv2.resize(grid, (int(grid_w * spacing_texels), int(grid_h * spacing_texels)), interpolation=cv2.INTER_CUBIC)
        total += upsampled[:height, :width]
        spacing_texels *= 2.0
    total /= total.std()
    return (0.5 + 0.45 * np.tanh(texture.contrast * total / 2.0)).astype(np.float32)


def checkerboard_albedo(
    texture: CheckerboardTexture, x_mm: np.ndarray, y_mm: np.ndarray, footprint_x_mm: np.ndarray, footprint_y_mm: np.ndarray
) -> np.ndarray:
    """The checkerboard box-filtered over each pixel's footprint, exactly and analytically.

    In square units (u, v) with the board's corner square [0, 1)^2 dark, the dark indicator
    is ((1 + P(u) P(v)) / 2) I(u) I(v), with P the +-1 parity and I the inside-the-board
    indicator: a sum of two products of one-dimensional functions, so the box filter is
    separable and each factor is a difference of its closed-form integral across the
    footprint. Corners therefore land exactly where the geometry puts them, and squares
    smaller than a pixel average to grey instead of aliasing.
    """
    u = x_mm / texture.square_mm + texture.columns / 2.0
    v = y_mm / texture.square_mm + texture.rows / 2.0
    width_u = np.maximum(footprint_x_mm / texture.square_mm, 1e-9)
    width_v = np.maximum(footprint_y_mm / texture.square_mm, 1e-9)
    inside_u, parity_u = _filtered_inside_and_parity(u, width_u, texture.columns)
    inside_v, parity_v = _filtered_inside_and_parity(v, width_v, texture.rows)
    darkness = 0.5 * (inside_u * inside_v + parity_u * parity_v)
    return (texture.light - (texture.light - texture.dark) * darkness).astype(np.float32)


def _filtered_inside_and_parity(u: np.ndarray, width: np.ndarray, squares: int) -> tuple[np.ndarray, np.ndarray]:
    """Box filters of width ``width`` of I(u) (1 on [0, squares]) and of P(u) I(u)."""
    low = np.clip(u - width / 2.0, 0.0, squares)
    high = np.clip(u + width / 2.0, 0.0, squares)
    return (high - low) / width, (_parity_integral(high) - _parity_integral(low)) / width


def _parity_integral(u: np.ndarray) -> np.ndarray:
    """The integral from 0 to u of P (+1 on [0, 1), -1 on [1, 2), ...): a triangle wave."""
    phase = np.mod(u, 2.0)
    return np.where(phase < 1.0, phase, 2.0 - phase)
