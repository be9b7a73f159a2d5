"""The self-calibration report's figures (matplotlib, Agg), each returned as PNG bytes."""

from __future__ import annotations

import io
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from calib.compare import CONSISTENT_SIGMAS, Comparison


def png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    try:
        figure.savefig(buffer, format="png", bbox_inches="tight", dpi=90)
    finally:
        plt.close(figure)
    return buffer.getvalue()


def image_axes(axes: plt.Axes, image_size: tuple[int, int]) -> None:
    axes.set_xlim(0, image_size[0] - 1)
    axes.set_ylim(image_size[1] - 1, 0)
    axes.set_aspect("equal")


def residual_scale(residual: np.ndarray, image_size: tuple[int, int]) -> tuple[float, float]:
    """(drawing scale, the 95th-percentile residual): that residual is drawn 4% of the width long."""
    magnitude = np.linalg.norm(residual, axis=1)
    typical = float(np.percentile(magnitude, 95)) if len(magnitude) else 1.0
    return 0.04 * image_size[0] / max(typical, 1e-9), typical


def scale_title(kind: str, scale: float, typical: float, image_size: tuple[int, int]) -> str:
    return f"{kind}, drawn {scale:.0f}x (an arrow of {0.04 * image_size[0]:.0f} px is {typical:.3f} px)"


def draw_residuals(
    axes: plt.Axes, observed: np.ndarray, residual: np.ndarray, scale: float, image_size: tuple[int, int], width: float
) -> float:
    """Residual vectors at their observed pixels, ``scale`` times their length; returns their RMS."""
    axes.quiver(
        observed[:, 0],
        observed[:, 1],
        scale * residual[:, 0],
        -scale * residual[:, 1],
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=width,
        color="tab:red",
    )
    image_axes(axes, image_size)
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))) if len(residual) else float("nan")


def residual_vectors(
    names: Sequence[str], frame_of: np.ndarray, observed: np.ndarray, residual: np.ndarray, image_size: tuple[int, int]
) -> tuple[bytes, float]:
    """One panel per frame with its residual vectors, all drawn at one scale (returned)."""
    scale, typical = residual_scale(residual, image_size)
    columns = min(6, len(names))
    rows = int(np.ceil(len(names) / columns))
    figure, grid = plt.subplots(rows, columns, figsize=(2.2 * columns, 2.2 * rows * image_size[1] / image_size[0] + 0.6), squeeze=False)
    for index, axes in enumerate(grid.ravel()):
        axes.set_xticks([])
        axes.set_yticks([])
        if index >= len(names):
            axes.axis("off")
            continue
        chosen = frame_of == index
        rms = draw_residuals(axes, observed[chosen], residual[chosen], scale, image_size, width=0.004)
        axes.set_title(f"{names[index]}: {rms:.3f} px", fontsize=7)
    figure.suptitle(scale_title("residual vectors", scale, typical, image_size), fontsize=9)
    return png(figure), scale


def residual_histogram(residual: np.ndarray) -> bytes:
    magnitude = np.linalg.norm(residual, axis=1)
    rms = float(np.sqrt(np.mean(magnitude**2)))
    figure, axes = plt.subplots(figsize=(6, 3))
    axes.hist(magnitude, bins=60, color="tab:blue")
    axes.axvline(rms, color="tab:red", label=f"RMS {rms:.4f} px")
    axes.set_xlabel("|residual| (px)")
    axes.set_ylabel("observations")
    axes.legend()
    return png(figure)


def coverage(observed: np.ndarray, image_size: tuple[int, int]) -> bytes:
    figure, axes = plt.subplots(figsize=(6, 6 * image_size[1] / image_size[0] + 0.5))
    counts = axes.hexbin(
        observed[:, 0], observed[:, 1], gridsize=30, extent=(0, image_size[0] - 1, 0, image_size[1] - 1), mincnt=1, cmap="Greens"
    )
    figure.colorbar(counts, ax=axes, label="observations")
    image_axes(axes, image_size)
    axes.set_title("where the features were", fontsize=10)
    return png(figure)


def uncertainty_map(grid: np.ndarray, sigma: np.ndarray, image_size: tuple[int, int]) -> bytes:
    figure, axes = plt.subplots(figsize=(6, 6 * image_size[1] / image_size[0] + 0.5))
    image = axes.pcolormesh(grid[..., 0], grid[..., 1], sigma, shading="gouraud", cmap="magma")
    figure.colorbar(image, ax=axes, label="projection 1-sigma (px)")
    lines = axes.contour(grid[..., 0], grid[..., 1], sigma, levels=5, colors="white", linewidths=0.7)
    axes.clabel(lines, fmt="%.3f", fontsize=7)
    image_axes(axes, image_size)
    axes.set_title("projection uncertainty from the covariance", fontsize=10)
    return png(figure)


def motion_plan(bases_mm: np.ndarray, moves_mm: Sequence[np.ndarray], axes_names: Sequence[str], observability: float | None) -> bytes:
    figure = plt.figure(figsize=(6, 5))
    axes = figure.add_subplot(projection="3d")
    for number, (base, moves) in enumerate(zip(bases_mm, moves_mm, strict=True), start=1):
        axes.scatter(*base, color="black", s=8)
        for move in moves:
            axes.quiver(*base, *move, color=f"C{number % 10}", arrow_length_ratio=0.1)
        axes.text(*base, str(number), fontsize=7)
    labels = [*axes_names, "", ""][:3]
    axes.set_xlabel(f"{labels[0]} (mm)")
    axes.set_ylabel(f"{labels[1]} (mm)")
    axes.set_zlabel(f"{labels[2]} (mm)")
    figure_text = f"observability {observability:.3f}" if observability is not None else "scripted session"
    axes.set_title(f"the groups of orthogonal moves in stage coordinates ({figure_text})", fontsize=9)
    return png(figure)


def projection_difference(comparison: Comparison, title: str) -> bytes:
    """The projection difference of two calibrations over the image, with the line where it
    reaches CONSISTENT_SIGMAS of what their uncertainties allow."""
    grid = comparison.grid
    u, v = grid[..., 0], grid[..., 1]
    figure, axes = plt.subplots(figsize=(8, 8 * (v.max() + 1) / (u.max() + 1) + 1.2), dpi=100)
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
    return png(figure)
