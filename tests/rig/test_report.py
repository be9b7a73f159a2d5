"""The calibration report, opened as a user would: in a browser (headless Chromium)."""

import os
import re
import shutil
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from rig.cli import app
from rig.report import weak_region
from tests.rig.browser import BrowserPage, headless, open_in_browser

DOCS_SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "images" / "report.png"
runner = CliRunner()


def test_the_demo_report_opens_in_a_browser_with_every_figure_and_the_verdict(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out), "--seed", "2"])
    assert result.exit_code == 0, result.output
    page = out / "report.html"
    assert page.exists() and sorted(p.name for p in (out / "report").iterdir()) == [
        "error_budget.png",
        "feature_coverage.png",
        "frame_residuals.png",
        "lens_distortion.png",
        "motion_plan.png",
        "projection_uncertainty.png",
        "residual_against_radius.png",
        "residual_histogram.png",
        "residual_vectors.png",
        "tracked_features.png",
    ]
    figures, loaded, verdict = open_in_browser(page)
    assert figures == loaded == 10  # every figure decoded in the browser
    match = re.match(
        r"RMS 0\.0\d\d px over 24 frames; fu known to \+/-(\d\.\d+) px total \((0\.0\d+) statistical, the rest the stage's", verdict
    )
    assert match is not None, verdict
    assert float(match.group(1)) > 10 * float(match.group(2))  # the default stage uncertainty dominates a perfect fake rig's noise
    screenshot = tmp_path / "report.png"
    shot = headless("--window-size=1200,1400", f"--screenshot={screenshot}", page.as_uri())
    assert screenshot.exists() and screenshot.stat().st_size > 50_000, shot.stderr[-500:]
    if os.environ.get("ACTIVECAL_UPDATE_DOCS"):
        shutil.copyfile(screenshot, DOCS_SCREENSHOT)
        with BrowserPage(page.as_uri()) as browser:  # and the figures further down the page
            browser.wait_for(
                "document.body && document.body.dataset.figures && document.body.dataset.loaded === document.body.dataset.figures"
            )
            browser.evaluate(
                "[...document.querySelectorAll('figcaption')].find(c => c.textContent === 'motion plan').parentElement.scrollIntoView(); 1"
            )
            browser.screenshot(DOCS_SCREENSHOT.with_name("report-figures.png"))
    # rig report rebuilds the page from what the calibration stored, without calibrating again.
    page.unlink()
    result = runner.invoke(app, ["report", str(out)])
    assert result.exit_code == 0 and page.exists(), result.output
    result = runner.invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 1 and "is not a session" in result.output


def test_the_weak_region_is_named_where_the_uncertainty_grows():
    grid = np.stack(np.meshgrid(np.linspace(0, 999, 11), np.linspace(0, 999, 11)), axis=-1)
    radius = np.linalg.norm(grid - 499.5, axis=-1) / np.linalg.norm([499.5, 499.5])
    assert weak_region(grid, 0.01 + 0.0 * radius, (1000, 1000)).startswith("the projection is constrained evenly")
    text = weak_region(grid, 0.01 * (1 + 3 * radius**2), (1000, 1000))
    assert text.startswith("the image beyond ") and "% of its radius is weakly constrained" in text


def test_the_report_shows_each_rejected_frame_with_why(tmp_path):
    # A camera that hands back frame 3 again as frame 4: the frame is rejected by name, and the
    # report shows it beside the reason.
    from fakes.world import WorldCamera, default_world
    from tests.rig.small_sessions import calibrated_session

    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    _, result, out = calibrated_session(tmp_path, world, "\n[camera]\nrepeat_grabs = [4]\n")
    assert "shows no motion relative to frame 3" in result["rejected"]["frame 4"]
    assert (out / "report" / "rejected_frames.png").stat().st_size > 20_000
    page = (out / "report.html").read_text()
    assert "<figcaption>rejected frames</figcaption>" in page and "<td>frame 4</td>" in page
    figures, loaded, _ = open_in_browser(out / "report.html")
    assert figures == loaded == 11
