"""The calibration report, opened as a user would: in a browser (headless Chromium)."""

import os
import re
import shutil
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from rig.cli import app
from rig.report import weak_region
from tests.rig.browser import headless, open_in_browser

DOCS_SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "images" / "report.png"
runner = CliRunner()


def test_the_demo_report_opens_in_a_browser_with_every_figure_and_the_verdict(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out), "--seed", "2"])
    assert result.exit_code == 0, result.output
    page = out / "report.html"
    assert page.exists() and sorted(p.name for p in (out / "report").iterdir()) == [
        "feature_coverage.png",
        "lens_distortion.png",
        "motion_plan.png",
        "projection_uncertainty.png",
        "residual_against_radius.png",
        "residual_histogram.png",
        "residual_vectors.png",
    ]
    figures, loaded, verdict = open_in_browser(page)
    assert figures == loaded == 7  # every figure decoded in the browser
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
