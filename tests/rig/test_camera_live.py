"""`rig camera live` as a user sees it: the page in headless Chromium refreshes the frame, the
sharpness figure and the histogram; the sharpness figure peaks at focus."""

from __future__ import annotations

import re
import urllib.request

import numpy as np

from fakes.camera import FakeCamera
from fakes.world import WorldCamera, default_world
from rig.live import LiveView, frame_statistics
from tests.rig.browser import headless


def small_world(defocus_px: float = 0.0):
    world = default_world(4)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    world.photometry = world.photometry.model_copy(update={"defocus_px": defocus_px})
    return world


def test_the_sharpness_figure_peaks_at_focus_and_the_histogram_counts_every_pixel():
    figures = []
    for blur in (0.0, 1.5, 4.0):
        image = FakeCamera(small_world(blur)).grab().image
        statistics = frame_statistics(image)
        assert sum(statistics["histogram"]) == image.size
        figures.append(statistics["sharpness"])
    assert figures[0] > figures[1] > figures[2]


def test_the_live_page_refreshes_in_a_browser_and_serves_only_this_machine():
    view = LiveView(FakeCamera(small_world()), port=0).start()
    try:
        assert view.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(view.url + "frame.png", timeout=10) as reply:
            assert reply.read(8) == b"\x89PNG\r\n\x1a\n"
        dom = headless("--virtual-time-budget=3000", "--dump-dom", view.url).stdout
        updates = re.search(r'<body data-updates="(\d+)"', dom)
        assert updates is not None and int(updates.group(1)) >= 2, dom[:400]  # refreshed, more than once
        sharpness = re.search(r'<span class="figure" id="sharpness">([0-9.]+)</span>', dom)
        assert sharpness is not None and float(sharpness.group(1)) > 0, dom[:400]
        assert "320 x 256 px, live" in dom
    finally:
        view.close()
    assert np.isfinite(view.statistics()["sharpness"])
