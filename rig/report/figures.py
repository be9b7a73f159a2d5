"""The self-calibration report's figures (matplotlib, Agg), each returned as PNG bytes."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from calib.camera import CameraModel, pixels_from_normalised
from calib.compare import CONSISTENT_SIGMAS, Comparison, image_grid

# The figures are laid out by hand, in inches: matplotlib's automatic layouts (bbox_inches
# "tight", constrained layout) draw or measure every artist once more, which was a third of
# the report's time.
IMAGE_PANEL_IN = 4.6
COLORBAR_IN = 0.18
# zlib level of the PNGs: 3 rather than Pillow's 6 took a 24-frame report from 0.55 to 0.43 s
# for 11% larger files (643 -> 713 KiB).
PNG_COMPRESS_LEVEL = 3


def png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    try:
        figure.savefig(buffer, format="png", dpi=90, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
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
    return f"{kind}, drawn {scale:.0f}x (a vector of {0.04 * image_size[0]:.0f} px is {typical:.3f} px)"


def residual_lines(observed: np.ndarray, residual: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every residual vector as a segment from its observed pixel, ``scale`` times
    its length, the segments separated by NaN so that one line draws them all: a quiver makes
    a polygon object per arrow, which took a second for a 24-frame session's 19,000 (their
    heads were not legible at that size anyway)."""
    segments = np.full((len(observed), 3, 2), np.nan)
    segments[:, 0] = observed
    segments[:, 1] = observed + scale * residual
    return segments[..., 0].ravel(), segments[..., 1].ravel()


def rms_length(residual: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))) if len(residual) else float("nan")


def draw_residuals(
    axes: plt.Axes, observed: np.ndarray, residual: np.ndarray, scale: float, image_size: tuple[int, int], linewidth_pt: float
) -> float:
    """Residual vectors from a dot at their observed pixels, ``scale`` times their length;
    returns their RMS."""
    axes.plot(*residual_lines(observed, residual, scale), color="tab:red", linewidth=linewidth_pt)
    axes.plot(observed[:, 0], observed[:, 1], linestyle="none", marker=".", markersize=1.5 * linewidth_pt, color="tab:red")
    image_axes(axes, image_size)
    return rms_length(residual)


def residual_vectors(
    names: Sequence[str], frame_of: np.ndarray, observed: np.ndarray, residual: np.ndarray, image_size: tuple[int, int]
) -> tuple[bytes, float]:
    """One panel per frame with its residual vectors, all drawn at one scale (returned).

    The panels are tiled in one axes rather than drawn in an axes each: matplotlib spent
    about 10 ms setting up each of a 24-frame session's axes."""
    scale, typical = residual_scale(residual, image_size)
    width, height = image_size
    columns = min(6, len(names))
    rows = int(np.ceil(len(names) / columns))
    gap, title_room = 0.06 * width, 0.14 * height
    pitch = np.array([width + gap, height + title_room])
    mosaic = (columns * pitch[0], rows * pitch[1])
    figure_width_in, title_in = 2.3 * columns, 0.45
    axes_height_in = figure_width_in * mosaic[1] / mosaic[0]
    figure = plt.figure(figsize=(figure_width_in, axes_height_in + title_in))
    axes = figure.add_axes((0.0, 0.0, 1.0, axes_height_in / (axes_height_in + title_in)))
    vectors_x, vectors_y, tails, outline = [], [], [], []
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height], [0, 0], [np.nan, np.nan]], float)
    for index, name in enumerate(names):
        row, column = divmod(index, columns)
        offset = np.array([column * pitch[0] + gap / 2, row * pitch[1] + title_room])
        chosen = frame_of == index
        x, y = residual_lines(observed[chosen] + offset, residual[chosen], scale)
        vectors_x.append(x)
        vectors_y.append(y)
        tails.append(observed[chosen] + offset)
        outline.append(corners + offset)
        axes.text(
            offset[0] + width / 2,
            offset[1] - 0.03 * height,
            f"{name}: {rms_length(residual[chosen]):.3f} px",
            ha="center",
            va="bottom",
            fontsize=7,
        )
    axes.plot(np.concatenate(vectors_x), np.concatenate(vectors_y), color="tab:red", linewidth=0.6, antialiased=False)
    dots = np.concatenate(tails)
    axes.plot(dots[:, 0], dots[:, 1], linestyle="none", marker=".", markersize=0.75, color="tab:red")
    frames = np.concatenate(outline)
    axes.plot(frames[:, 0], frames[:, 1], color="black", linewidth=0.6)
    margin = 0.01 * height  # keeps the outline's outer edges inside the axes
    axes.set_xlim(-margin, mosaic[0] + margin)
    axes.set_ylim(mosaic[1] + margin, -margin)
    axes.set_aspect("equal")
    axes.axis("off")
    figure.suptitle(scale_title("residual vectors", scale, typical, image_size), fontsize=9)
    return png(figure), scale


def residual_histogram(residual: np.ndarray) -> bytes:
    magnitude = np.linalg.norm(residual, axis=1)
    rms = float(np.sqrt(np.mean(magnitude**2)))
    figure, axes = plt.subplots(figsize=(6, 3))
    figure.subplots_adjust(left=0.13, right=0.97, bottom=0.17, top=0.96)
    axes.hist(magnitude, bins=60, color="tab:blue", histtype="stepfilled")
    axes.axvline(rms, color="tab:red", label=f"RMS {rms:.4f} px")
    axes.set_xlabel("|residual| (px)")
    axes.set_ylabel("observations")
    axes.legend(loc="upper right")
    return png(figure)


def residual_against_radius(radius_px: np.ndarray, mean_px: np.ndarray, error_px: np.ndarray, adequate: bool) -> bytes:
    """The refinement's radial residual per ring around the principal point with its 2-sigma
    bars: flat at zero when the lens model is enough."""
    figure, axes = plt.subplots(figsize=(6, 3))
    figure.subplots_adjust(left=0.15, right=0.97, bottom=0.17, top=0.9)
    axes.axhline(0.0, color="0.5", linewidth=0.8)
    axes.errorbar(radius_px, mean_px, yerr=2 * np.asarray(error_px), fmt="o-", color="tab:blue" if adequate else "tab:red", capsize=3)
    axes.set_xlabel("distance from the principal point (px)")
    axes.set_ylabel("mean radial residual (px)")
    axes.set_title("the lens model is enough" if adequate else "the lens model is not enough: a radial pattern remains", fontsize=9)
    return png(figure)


def image_figure(image_size: tuple[int, int]) -> tuple[Figure, plt.Axes, plt.Axes]:
    """(figure, image axes of the image's aspect, colorbar axes beside it)."""
    left_in, bottom_in, top_in, right_in = 0.7, 0.45, 0.4, 1.35
    width_in = IMAGE_PANEL_IN
    height_in = IMAGE_PANEL_IN * image_size[1] / image_size[0]
    figure_size = (left_in + width_in + right_in, bottom_in + height_in + top_in)
    figure = plt.figure(figsize=figure_size)

    def box(left: float, width: float) -> tuple[float, float, float, float]:
        return (left / figure_size[0], bottom_in / figure_size[1], width / figure_size[0], height_in / figure_size[1])

    axes = figure.add_axes(box(left_in, width_in))
    colorbar_axes = figure.add_axes(box(left_in + width_in + 0.15, COLORBAR_IN))
    return figure, axes, colorbar_axes


def coverage(observed: np.ndarray, image_size: tuple[int, int]) -> bytes:
    figure, axes, colorbar_axes = image_figure(image_size)
    counts = axes.hexbin(
        observed[:, 0], observed[:, 1], gridsize=30, extent=(0, image_size[0] - 1, 0, image_size[1] - 1), mincnt=1, cmap="Greens"
    )
    figure.colorbar(counts, cax=colorbar_axes, label="observations")
    image_axes(axes, image_size)
    axes.set_title("where the features were", fontsize=10)
    return png(figure)


def uncertainty_map(grid: np.ndarray, sigma: np.ndarray, image_size: tuple[int, int]) -> bytes:
    figure, axes, colorbar_axes = image_figure(image_size)
    image = axes.pcolormesh(grid[..., 0], grid[..., 1], sigma, shading="gouraud", cmap="magma")
    figure.colorbar(image, cax=colorbar_axes, label="projection 1-sigma (px)")
    lines = axes.contour(grid[..., 0], grid[..., 1], sigma, levels=5, colors="white", linewidths=0.7)
    axes.clabel(lines, fmt="%.3f", fontsize=7)
    image_axes(axes, image_size)
    axes.set_title("projection uncertainty from the covariance", fontsize=10)
    return png(figure)


def distortion_field(camera: CameraModel, image_size: tuple[int, int]) -> bytes:
    """How far the lens moves each pixel from where a pinhole camera with the same K would put
    its ray (px): the distortion the calibration estimated, as a map with arrows."""
    grid = image_grid(image_size, 32)
    rays = camera.rays(grid)
    pinhole = pixels_from_normalised(camera.K, rays)
    shift = grid - pinhole
    magnitude = np.linalg.norm(shift, axis=-1)
    figure, axes, colorbar_axes = image_figure(image_size)
    image = axes.pcolormesh(grid[..., 0], grid[..., 1], magnitude, shading="gouraud", cmap="cividis")
    figure.colorbar(image, cax=colorbar_axes, label="lens displacement (px)")
    if magnitude.max() > 0:
        lines = axes.contour(grid[..., 0], grid[..., 1], magnitude, levels=5, colors="white", linewidths=0.7)
        axes.clabel(lines, fmt="%.1f", fontsize=7)
        step = slice(None, None, 4)
        # Each arrow ends at a pixel and starts where the pinhole would have put its ray.
        at, arrow = grid[step, step], shift[step, step]
        axes.quiver(at[..., 0], at[..., 1], arrow[..., 0], arrow[..., 1], color="white", angles="xy", pivot="tip", width=0.004)
    image_axes(axes, image_size)
    axes.set_title("lens distortion: where the lens moves each pixel from the pinhole's", fontsize=9)
    return png(figure)


def motion_plan(bases_mm: np.ndarray, moves_mm: Sequence[np.ndarray], axes_names: Sequence[str], observability: float | None) -> bytes:
    """Each group's base and its moves as arrows, a colour and a legend entry per group, the
    axes wide enough for every arrow's tip."""
    figure = plt.figure(figsize=(8.5, 7))
    axes: Any = figure.add_axes((0.0, 0.02, 0.7, 0.9), projection="3d")  # mplot3d ships no type information
    bases = np.asarray(bases_mm, float)
    tips = np.concatenate([base + np.asarray(moves, float) for base, moves in zip(bases, moves_mm, strict=True)])
    for number, (base, moves) in enumerate(zip(bases, moves_mm, strict=True), start=1):
        colour = f"C{(number - 1) % 10}"
        moves = np.asarray(moves, float)
        tails = np.repeat(np.atleast_2d(base), len(moves), axis=0)
        axes.quiver(*tails.T, *moves.T, color=colour, arrow_length_ratio=0.12, linewidth=1.6)
        axes.scatter(*base, color=colour, s=28, depthshade=False, label=f"group {number}")
        axes.text(*base, f" {number}", fontsize=8, color=colour)
    everything = np.concatenate([bases, tips])
    low, high = everything.min(axis=0), everything.max(axis=0)
    margin = 0.06 * np.maximum(high - low, 1.0)
    axes.set_xlim(low[0] - margin[0], high[0] + margin[0])
    axes.set_ylim(low[1] - margin[1], high[1] + margin[1])
    axes.set_zlim(low[2] - margin[2], high[2] + margin[2])
    axes.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 0.95), title="base (dot), moves (arrows)", title_fontsize=8)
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
    figure, axes = plt.subplots(figsize=(8, 8 * (v.max() + 1) / (u.max() + 1) + 1.2), dpi=100, layout="constrained")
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
