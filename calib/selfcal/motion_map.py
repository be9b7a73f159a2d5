"""The refined model's motion of every base pixel, for tracking through it.

A stage move carries a base-frame pixel to where the model (lens, plane, stage-to-camera
rotation) says it appears in the moved frame. Resampling the moved frame through that map
makes it look like the base frame (``tracking.track_through_map``). The map is smooth, so it
is computed on a grid of MAP_PITCH_PX and interpolated bilinearly (error below 1e-3 px); the
grid's lens is undone once per model, not once per frame (it was half of the cost). The
frame is resampled in strips of rows, so no full-size map is ever held (two float32 maps
were 32 MiB a tracking thread at 2048^2).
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

    def warp_back(self, moved_gray: np.ndarray, group_index: int, move_mm: np.ndarray) -> np.ndarray:
        """The moved frame resampled onto the base frame's pixels: where the model is right, it
        looks like the base frame (zero outside the moved frame)."""
        moved = transfer_ideal(self.solution, group_index, self._grid_ideal, move_mm)
        coarse = moved.reshape(*self._grid_shape, 2).astype(np.float32)
        coarse_x, coarse_y = np.ascontiguousarray(coarse[..., 0]), np.ascontiguousarray(coarse[..., 1])
        warped = np.empty((self.height, self.width), moved_gray.dtype)
        pitch, margin = MAP_PITCH_PX, self._margin
        columns = slice(margin, margin + self.width)
        for top in range(0, self.height, STRIP_ROWS):
            bottom = min(top + STRIP_ROWS, self.height)
            # Grid rows top / pitch .. bottom / pitch + 1 hold every sample the strip's
            # interpolation reads: resizing them alone gives the rows the whole grid would.
            first, last = top // pitch, min(-(-bottom // pitch) + 2, self._grid_shape[0])
            size = (pitch * self._grid_shape[1], pitch * (last - first))
            rows = slice(margin + top - pitch * first, margin + bottom - pitch * first)
            map_x = cv2.resize(coarse_x[first:last], size, interpolation=cv2.INTER_LINEAR)[rows, columns]
            map_y = cv2.resize(coarse_y[first:last], size, interpolation=cv2.INTER_LINEAR)[rows, columns]
            cv2.remap(moved_gray, map_x, map_y, cv2.INTER_LINEAR, dst=warped[top:bottom], borderMode=cv2.BORDER_CONSTANT)
        return warped
