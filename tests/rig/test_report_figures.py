"""The report's figures drawn as a reader needs them: nothing cut off, nothing outside its axes."""

from __future__ import annotations

import numpy as np

from rig.report import figures, wand_figures


def drawn(monkeypatch, module, draw):
    """The matplotlib figure ``draw()`` makes, drawn, instead of its PNG."""
    captured = []
    monkeypatch.setattr(module, "png", lambda figure: captured.append(figure) or b"")
    draw()
    (figure,) = captured
    figure.canvas.draw()
    return figure


def test_the_wand_bar_length_histogram_keeps_its_axis_label_on_the_figure(monkeypatch):
    lengths = np.random.default_rng(0).normal(750.6, 0.3, 200)
    figure = drawn(monkeypatch, wand_figures, lambda: wand_figures.bar_lengths(lengths, 750.6))
    label = figure.axes[0].xaxis.label.get_window_extent()
    assert label.y0 >= 0 and label.x0 >= 0 and label.x1 <= figure.bbox.width  # inside the picture


def test_the_motion_plan_holds_every_arrow_and_names_every_group(monkeypatch):
    rng = np.random.default_rng(1)
    bases = rng.uniform(-250, -50, (6, 3))
    moves = [rng.uniform(-200, 200, (2, 3)) for _ in range(6)]
    figure = drawn(monkeypatch, figures, lambda: figures.motion_plan(bases, moves, ["X", "Y", "Z"], 0.6))
    axes = figure.axes[0]
    tips = np.concatenate([base + move for base, move in zip(bases, moves, strict=True)])
    for limits, values in zip((axes.get_xlim(), axes.get_ylim(), axes.get_zlim()), tips.T, strict=True):
        assert limits[0] <= values.min() and values.max() <= limits[1]
    assert [text.get_text() for text in axes.get_legend().get_texts()] == [f"group {n}" for n in range(1, 7)]
