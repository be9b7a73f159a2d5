"""The report's figures that say where the uncertainty and the trouble came from: the error
budget and the frames' residuals as bars (read faster than the tables beside them), the
rejected frames as thumbnails with their reasons, and one frame with its tracked features."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from calib import PARAMETER_NAMES
from rig.records import ErrorBudgetRecord
from rig.report.figures import image_axes, png  # sets matplotlib's Agg backend first

THUMBNAILS_SHOWN = 6
WORST_LABELLED = 5


def budget_shares(budget: ErrorBudgetRecord) -> bytes:
    """Each intrinsic's total variance split among its sources (the statistical part and each
    of the stage's terms): the terms add as variances, so each bar is a whole, and the 1-sigma
    total is written at its end."""
    sources = {"statistical": budget.statistical, **budget.terms}
    names = [n for n in PARAMETER_NAMES if n in budget.total]
    figure, axes = plt.subplots(figsize=(7.5, 0.45 * len(names) + 1.4))
    figure.subplots_adjust(left=0.1, right=0.8, bottom=0.32, top=0.9)
    left = np.zeros(len(names))
    for number, (source, values) in enumerate(sources.items()):
        variance = np.array([values[n] ** 2 for n in names])
        total = np.array([budget.total[n] ** 2 for n in names])
        share = 100.0 * np.divide(variance, total, out=np.zeros_like(variance), where=total > 0)
        axes.barh(names, share, left=left, color=f"C{number % 10}", label=source)
        left += share
    for row, name in enumerate(names):
        axes.text(101, row, f"{budget.total[name]:.4f} px", va="center", fontsize=8)
    axes.set_xlim(0, 100)
    axes.invert_yaxis()
    axes.set_xlabel("share of the variance (%); the 1-sigma total at the right")
    axes.set_title("where each intrinsic's uncertainty comes from", fontsize=9)
    axes.legend(fontsize=7, ncol=min(len(sources), 4), loc="upper center", bbox_to_anchor=(0.5, -0.28))
    return png(figure)


def frame_residuals(frame_rms_px: dict[str, float], rejected: Sequence[str]) -> bytes:
    """Every frame's reprojection RMS in acquisition order, the worst few named; rejected frames
    marked along the axis."""
    names = sorted(set(frame_rms_px) | set(rejected), key=lambda name: (len(name), name))
    values = np.array([frame_rms_px.get(n, np.nan) for n in names])
    figure, axes = plt.subplots(figsize=(7.5, 2.8))
    figure.subplots_adjust(left=0.1, right=0.98, bottom=0.18, top=0.88)
    positions = np.arange(len(names))
    axes.bar(positions, np.nan_to_num(values), color="tab:blue", width=0.8)
    worst = [i for i in np.argsort(-np.nan_to_num(values, nan=-1.0))[:WORST_LABELLED] if np.isfinite(values[i])]
    for index in worst:
        axes.text(positions[index], values[index], names[index].removeprefix("frame "), ha="center", va="bottom", fontsize=7)
    for index, name in enumerate(names):
        if name in rejected:
            axes.plot(positions[index], 0, marker="x", color="tab:red", markersize=7)
    axes.set_xlabel("frame (in acquisition order; the worst numbered, a red x for each rejected)")
    axes.set_ylabel("reprojection RMS (px)")
    axes.set_title("each frame's residuals", fontsize=9)
    return png(figure)


def thumbnails(frames: Sequence[tuple[str, str, np.ndarray]]) -> bytes:
    """Up to six rejected frames, (name, reason, image) each, small, with why they went."""
    shown = list(frames)[:THUMBNAILS_SHOWN]
    columns = min(3, len(shown))
    rows = int(np.ceil(len(shown) / columns))
    height_in = 3.2 * rows + 0.9  # each row's image under its four lines of reason, the heading above
    figure, grid = plt.subplots(rows, columns, figsize=(3.0 * columns, height_in), squeeze=False)
    figure.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=1.0 - 1.1 / height_in, hspace=0.7, wspace=0.08)
    for axes, (name, reason, image) in zip(grid.flat, shown, strict=False):
        axes.imshow(image, cmap="gray", vmin=0, vmax=65535 if image.dtype == np.uint16 else 255)
        axes.set_title("\n".join(textwrap.wrap(f"{name}: {reason}", 44)[:4]), fontsize=7)
        axes.set_axis_off()
    for axes in list(grid.flat)[len(shown) :]:
        axes.set_axis_off()
    more = f" ({len(frames) - len(shown)} more in the table)" if len(frames) > len(shown) else ""
    figure.suptitle(f"rejected frames{more}", fontsize=9)
    return png(figure)


def tracked_features(name: str, image: np.ndarray, points: np.ndarray, image_size: tuple[int, int]) -> bytes:
    """One frame with the features the calibration used on it."""
    figure, axes = plt.subplots(figsize=(6.0, 6.0 * image_size[1] / image_size[0] + 0.5))
    figure.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.93)
    axes.imshow(image, cmap="gray", vmin=0, vmax=65535 if image.dtype == np.uint16 else 255)
    axes.scatter(points[:, 0], points[:, 1], s=16, facecolors="none", edgecolors="#00d5ff", linewidths=1.0)
    image_axes(axes, image_size)
    axes.set_axis_off()
    axes.set_title(f"{name}: the {len(points)} tracked features the calibration used", fontsize=9)
    return png(figure)
