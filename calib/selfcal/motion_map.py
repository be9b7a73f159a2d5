"""The refined model's motion of every base pixel, for tracking through it.

A stage move carries a base-frame pixel to where the model (lens, plane, stage-to-camera
rotation) says it appears in the moved frame. Resampling the moved frame through that map
makes it look like the base frame (``tracking.track_through_map``). The map is smooth, so it
is computed on a grid of MAP_PITCH_PX and interpolated bilinearly; the grid's lens is undone
once per model, not once per frame (it was half of the cost). The frame is resampled in
strips of rows, so no full-size map is ever held (two float32 maps were 32 MiB a tracking
thread at 2048^2).

The interpolation misses the exact motion by about 1e-3 px, and not at random: a curved map
lies on one side of its chords. A track measured on the warped frame is where the *warp*
carried its texture from, so it is read back through the same interpolated map
(``MotionModel.mapped``), not the exact one: read through the exact one, a fisheye's tracks
overshot their motion by 1e-5 of it and its focal length came out 0.0015 % short (2-3 sigma)
on every seed; read through the warp's own map, the bias is gone (measured on two seeds: -0.009
and -0.007 px before, -0.001 and +0.0003 px after, as with a map of every pixel).
"""

from __future__ import annotations

import cv2
import numpy as np

from calib.camera import ideal_coordinates
from calib.selfcal.refine import RefinedSolution, transfer_ideal, transfer_points

MAP_PITCH_PX = 4
STRIP_ROWS = 128  # a multiple of MAP_PITCH_PX


class MotionModel:
    """The motion of base pixels of any refined group by any stage move, for one solution."""

    def __init__(self, solution: RefinedSolution, image_size: tuple[int, int]) -> None:
        self.solution = solution
        self.width, self.height = image_size
        # cv2.resize by MAP_PITCH_PX maps output pixel p to input sample (p + 0.5) / pitch - 0.5,
        # so sample j of the grid sits at pixel pitch * j + (pitch - 1) / 2, less the output
        # margin of one pitch that keeps every image pixel between two samples.
        self._margin = MAP_PITCH_PX
        offset = (MAP_PITCH_PX - 1) / 2 - self._margin
        columns = (self.width + self._margin) // MAP_PITCH_PX + 2
        rows = (self.height + self._margin) // MAP_PITCH_PX + 2
        xs = MAP_PITCH_PX * np.arange(columns) + offset
        ys = MAP_PITCH_PX * np.arange(rows) + offset
        grid_x, grid_y = np.meshgrid(xs, ys)
        pixels = np.column_stack([grid_x.ravel(), grid_y.ravel()])
        self._grid_shape = (rows, columns)
        self._grid_ideal = ideal_coordinates(pixels, solution.K, solution.distortion, solution.lens_model)

    def transfer(self, group_index: int, base_pixels: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
        """(N, 2) where base pixels of the group appear after the move, exactly (no grid)."""
        return transfer_points(self.solution, group_index, np.asarray(base_pixels, float), move_mm)

    def move_map(self, group_index: int, move_mm: np.ndarray) -> MoveMap:
        """The map of one group's move, to warp its frame by and to read tracks back through."""
        moved = transfer_ideal(self.solution, group_index, self._grid_ideal, move_mm)
        coarse = moved.reshape(*self._grid_shape, 2).astype(np.float32)
        return MoveMap(self, np.ascontiguousarray(coarse[..., 0]), np.ascontiguousarray(coarse[..., 1]))

    def mapped(self, group_index: int, base_pixels: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
        """``MoveMap.at`` of one group's move."""
        return self.move_map(group_index, move_mm).at(base_pixels)

    def warp_back(self, moved_gray: np.ndarray, group_index: int, move_mm: np.ndarray) -> np.ndarray:
        """``MoveMap.warp_back`` of one group's move."""
        return self.move_map(group_index, move_mm).warp_back(moved_gray)


class MoveMap:
    """One move's grid of moved positions (x, y; float32) and the image size it covers."""

    def __init__(self, model: MotionModel, coarse_x: np.ndarray, coarse_y: np.ndarray) -> None:
        self.width, self.height, self._margin = model.width, model.height, model._margin
        self._coarse_x, self._coarse_y = coarse_x, coarse_y

    def at(self, base_pixels: np.ndarray) -> np.ndarray:
        """(N, 2) where ``warp_back``'s map carries base pixels (fractional ones too) from: the
        grid interpolated bilinearly as cv2.resize interpolates it there."""
        points = np.asarray(base_pixels, float).reshape(-1, 2)
        # Output pixel q of the resized grid reads input sample (q + 0.5) / pitch - 0.5; image
        # pixel p is output pixel p + margin.
        sample = (points + self._margin + 0.5) / MAP_PITCH_PX - 0.5
        rows, columns = self._coarse_x.shape
        column = np.clip(sample[:, 0], 0.0, columns - 1.0)
        row = np.clip(sample[:, 1], 0.0, rows - 1.0)
        left = np.minimum(np.floor(column).astype(int), columns - 2)
        top = np.minimum(np.floor(row).astype(int), rows - 2)
        across, down = column - left, row - top

        def at(grid: np.ndarray) -> np.ndarray:
            upper = grid[top, left] * (1.0 - across) + grid[top, left + 1] * across
            lower = grid[top + 1, left] * (1.0 - across) + grid[top + 1, left + 1] * across
            return upper * (1.0 - down) + lower * down

        return np.column_stack([at(self._coarse_x), at(self._coarse_y)])

    def warp_back(self, moved_gray: np.ndarray) -> np.ndarray:
        """The moved frame resampled onto the base frame's pixels: where the model is right, it
        looks like the base frame (zero outside the moved frame)."""
        coarse_x, coarse_y = self._coarse_x, self._coarse_y
        grid_rows = coarse_x.shape[0]
        warped = np.empty((self.height, self.width), moved_gray.dtype)
        pitch, margin = MAP_PITCH_PX, self._margin
        columns = slice(margin, margin + self.width)
        for top in range(0, self.height, STRIP_ROWS):
            bottom = min(top + STRIP_ROWS, self.height)
            # Grid rows top / pitch .. bottom / pitch + 1 hold every sample the strip's
            # interpolation reads: resizing them alone gives the rows the whole grid would.
            first, last = top // pitch, min(-(-bottom // pitch) + 2, grid_rows)
            size = (pitch * coarse_x.shape[1], pitch * (last - first))
            rows = slice(margin + top - pitch * first, margin + bottom - pitch * first)
            map_x = cv2.resize(coarse_x[first:last], size, interpolation=cv2.INTER_LINEAR)[rows, columns]
            map_y = cv2.resize(coarse_y[first:last], size, interpolation=cv2.INTER_LINEAR)[rows, columns]
            cv2.remap(moved_gray, map_x, map_y, cv2.INTER_LINEAR, dst=warped[top:bottom], borderMode=cv2.BORDER_CONSTANT)
        return warped
