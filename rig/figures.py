"""Figures of calibrations, drawn with matplotlib's Agg backend into PNG files."""

from __future__ import annotations

import io
import os

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt
import numpy as np

from calib.compare import CONSISTENT_SIGMAS, Comparison
from rig.storage import write_bytes_atomic


def projection_difference_figure(comparison: Comparison, path: str | os.PathLike[str], title: str) -> None:
    """The projection difference over the image, with the line where it reaches
    CONSISTENT_SIGMAS of what the uncertainties allow."""
    grid = comparison.grid
    u, v = grid[..., 0], grid[..., 1]
    figure, axes = plt.subplots(figsize=(8, 8 * (v.max() + 1) / (u.max() + 1) + 1.2), dpi=100)
    try:
        image = axes.pcolormesh(u, v, comparison.difference_px, shading="gouraud", cmap="viridis")
        figure.colorbar(image, ax=axes, label="projection difference (px)")
        if np.any(comparison.allowed_px > 0):
            ratio = np.where(np.isfinite(comparison.ratio), comparison.ratio, 0.0)
            lines = axes.contour(u, v, ratio, levels=[CONSISTENT_SIGMAS], colors="white", linewidths=1.5)
            axes.clabel(lines, fmt=f"{CONSISTENT_SIGMAS:g} sigma")
        axes.set_xlim(u.min(), u.max())
        axes.set_ylim(v.max(), v.min())
        axes.set_aspect("equal")
        axes.set_xlabel("u (px)")
        axes.set_ylabel("v (px)")
        axes.set_title(title, fontsize=10)
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", bbox_inches="tight")
    finally:
        plt.close(figure)
    write_bytes_atomic(path, buffer.getvalue())
