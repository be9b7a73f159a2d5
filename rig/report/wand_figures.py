"""The wand report's figures (matplotlib, Agg), each returned as PNG bytes."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt
import numpy as np

from rig.report.figures import draw_residuals, png, residual_scale, scale_title

SIDES = ("left", "right")


def bar_lengths(lengths_mm: np.ndarray, bar_length_mm: float) -> bytes:
    """The |AC| distance of every frame, triangulated freely, against the wand's length."""
    figure, axes = plt.subplots(figsize=(6, 3.2))
    figure.subplots_adjust(left=0.11, right=0.97, bottom=0.2, top=0.95)  # room for the x label
    axes.hist(lengths_mm, bins=40, color="tab:blue")
    axes.axvline(bar_length_mm, color="black", linestyle="--", label=f"wand {bar_length_mm:g} mm")
    axes.axvline(
        float(np.mean(lengths_mm)),
        color="tab:red",
        label=f"reconstructed {np.mean(lengths_mm):.2f} +/- {np.std(lengths_mm):.2f} mm",
    )
    axes.set_xlabel("|AC| triangulated without the bar-length constraint (mm)")
    axes.set_ylabel("frames")
    axes.legend(fontsize=8)
    return png(figure)


def reprojection_per_camera(
    residual: np.ndarray, camera: np.ndarray, observed: np.ndarray, image_sizes: list[tuple[int, int]], names: list[str]
) -> bytes:
    """Per camera: the residual vectors where the markers were (one scale for all), and the
    histogram of their lengths with the RMS."""
    magnitude = np.linalg.norm(residual, axis=1)
    image_size = image_sizes[0]
    scale, typical = residual_scale(residual, image_size)
    figure, grid = plt.subplots(
        2,
        len(names),
        figsize=(5 * len(names), 5 * image_size[1] / image_size[0] + 3.2),
        height_ratios=[image_size[1] / image_size[0], 0.45],
        squeeze=False,
    )
    for index, side in enumerate(names):
        chosen = camera == index
        vectors, histogram = grid[0, index], grid[1, index]
        rms = draw_residuals(vectors, observed[chosen], residual[chosen], scale, image_sizes[index], linewidth_pt=0.7)
        vectors.set_title(f"{side}: {int(chosen.sum())} markers, RMS {rms:.3f} px", fontsize=9)
        histogram.hist(magnitude[chosen], bins=40, color="tab:blue")
        histogram.axvline(rms, color="tab:red", label=f"RMS {rms:.4f} px")
        histogram.set_xlabel("|residual| (px)")
        histogram.legend(fontsize=8)
    figure.suptitle(scale_title("reprojection residuals", scale, typical, image_size), fontsize=9)
    return png(figure)


def _frustum(
    axes: Any,  # a 3-D Axes; mplot3d ships no type information
    centre: np.ndarray,
    camera_to_left: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    depth_mm: float,
    colour: str,
    label: str,
) -> None:
    """A camera drawn as the pyramid of its field of view, cut at ``depth_mm``."""
    width, height = image_size
    corners_px = np.array([[0.0, 0.0], [width - 1.0, 0.0], [width - 1.0, height - 1.0], [0.0, height - 1.0]])
    rays = np.column_stack([corners_px, np.ones(4)]) @ np.linalg.inv(K).T
    corners = centre + (rays * depth_mm) @ camera_to_left.T
    for corner in corners:
        axes.plot(*np.column_stack([centre, corner]), color=colour, linewidth=0.8)
    loop = np.vstack([corners, corners[:1]])
    axes.plot(loop[:, 0], loop[:, 1], loop[:, 2], color=colour, linewidth=0.8)
    axes.text(*centre, label, color=colour, fontsize=8)


def cameras_and_volume(
    K: list[np.ndarray],
    R: list[np.ndarray],
    T_mm: list[np.ndarray],
    image_sizes: list[tuple[int, int]],
    names: list[str],
    ends_a: np.ndarray,
    ends_c: np.ndarray,
) -> bytes:
    """The cameras (camera 0's frame, mm) with the wand's ends where they were seen, and the
    box they fill: the volume the calibration is supported in."""
    figure = plt.figure(figsize=(7, 6))
    axes = figure.add_subplot(projection="3d")
    ends = np.vstack([ends_a, ends_c])
    depth = 0.35 * float(np.median(ends[:, 2])) if len(ends) else 500.0
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for index, name in enumerate(names):
        centre = -R[index].T @ T_mm[index]
        _frustum(axes, centre, R[index].T, K[index], image_sizes[index], depth, colours[index % len(colours)], name)
    if len(ends):
        shown = np.linspace(0, len(ends_a) - 1, min(len(ends_a), 150)).astype(int)
        for a, c in zip(ends_a[shown], ends_c[shown], strict=True):
            axes.plot(*np.column_stack([a, c]), color="0.6", linewidth=0.5)
        axes.scatter(*ends_a[shown].T, s=3, color="tab:green", label="marker A")
        axes.scatter(*ends_c[shown].T, s=3, color="tab:purple", label="marker C")
        low, high = ends.min(axis=0), ends.max(axis=0)
        # The box's twelve edges join the corners that differ in one coordinate.
        corners = np.array([[(low, high)[(k >> axis) & 1][axis] for axis in range(3)] for k in range(8)])
        for k in range(8):
            for axis in range(3):
                if not (k >> axis) & 1:
                    axes.plot(*corners[[k, k | (1 << axis)]].T, color="0.3", linewidth=0.6, linestyle=":")
        axes.legend(fontsize=8, loc="upper left")
    axes.set_xlabel("x (mm)")
    axes.set_ylabel("y (mm)")
    axes.set_zlabel("z (mm)")
    baselines = ", ".join(f"{np.linalg.norm(T):.1f}" for T in T_mm[1:])
    axes.set_title(f"the cameras (baseline {baselines} mm) and the wand volume", fontsize=9)
    return png(figure)
