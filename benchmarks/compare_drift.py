#!/usr/bin/env python
"""What ``rig compare`` says of two calibrations of one camera, and of the same camera after a
bump: the numbers and the two maps the user guide shows ("Checking a calibration").

Three sessions of the built-in fake rig, acquired and calibrated as a user runs them (the CLI:
``rig demo`` for two seeds, then the same plan and world with the camera's principal point
moved by (+0.3, -0.2) px, as a bump or a refocus moves it), and ``rig compare`` between the
first and each of the others. Targets (exit code 1 when missed): the two seeds of one camera
are consistent (their projection difference within 3 sigma everywhere), and the bumped camera
is not (the drift is found).

Run: python benchmarks/compare_drift.py [--workers 2] (--write-docs also redraws
docs/images/compare-two-sessions.png and compare-after-a-bump.png)
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads

IMAGES = Path(__file__).resolve().parent.parent / "docs" / "images"
BUMP_PX = (0.3, -0.2)
SEEDS = (0, 1)


def rig(*arguments: str) -> str:
    """One rig command as a user types it; its standard output (it must succeed)."""
    from typer.testing import CliRunner

    from rig.cli import app

    result = CliRunner().invoke(app, list(arguments))
    if result.exit_code != 0:
        raise RuntimeError(f"rig {' '.join(arguments)}: {result.output}")
    return result.stdout


def demo_session(task: tuple[str, int]) -> str:
    folder, seed = task
    out = Path(folder) / f"seed{seed}"
    rig("demo", "--seed", str(seed), "--out", str(out), "--json")
    return str(out)


def bumped_session(folder: str) -> str:
    """The demo's world of seed 0 with the principal point moved, planned, acquired and
    calibrated as a user would with a world file of that camera."""
    from rig.app.demo import demo_config
    from rig.hardware import simulated_world
    from rig.storage import write_model_atomic

    world = simulated_world(demo_config(SEEDS[0], "fake"))
    world.camera = world.camera.model_copy(update={"u0": world.camera.u0 + BUMP_PX[0], "v0": world.camera.v0 + BUMP_PX[1]})
    base = Path(folder)
    write_model_atomic(base / "bumped-world.json", world)
    config = base / "bumped.toml"
    config.write_text(f'[fake]\nworld = "{base / "bumped-world.json"}"\nseed = {SEEDS[0]}\n')
    rig("plan", "selfcal", "--out", str(base / "plan.json"), "--config", str(config), "--seed", str(SEEDS[0]))
    out = base / "bumped"
    rig("acquire", str(base / "plan.json"), "--out", str(out), "--config", str(config), "--dry-run")
    rig("calibrate", str(out))
    return str(out)


def run_task(task: tuple[str, str, int]) -> str:
    kind, folder, seed = task
    return demo_session((folder, seed)) if kind == "demo" else bumped_session(folder)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(parser, "rig compare: two calibrations of one camera, and one after a bump.")
    print(f"versions: {_common.versions()}")
    print(f"the built-in fake rig ('rig demo'), seeds {SEEDS[0]} and {SEEDS[1]}; the bump moves u0, v0 by {BUMP_PX} px")
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        tasks = [("demo", folder, seed) for seed in SEEDS] + [("bumped", folder, SEEDS[0])]
        with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
            first, second, bumped = pool.map(run_task, tasks)
        drawn = arguments.write_docs is not None
        rows, verdicts = [], {}
        for label, other, image in (
            (f"seed {SEEDS[0]} against seed {SEEDS[1]}", second, "compare-two-sessions.png"),
            (f"seed {SEEDS[0]} against the bumped camera", bumped, "compare-after-a-bump.png"),
        ):
            figure = ["--out", str(IMAGES / image)] if drawn else []
            summary = json.loads(rig("compare", first, other, "--json", *figure))
            verdicts[label] = summary
            rows.append(
                [
                    label,
                    f"{summary['median_difference_px']:.4f}",
                    f"{summary['max_difference_px']:.4f}",
                    f"{summary['max_sigmas']:.1f}",
                    "consistent" if summary["consistent"] else "not consistent",
                ]
            )
    header = ["sessions", "median difference (px)", "largest (px)", "largest / its 1-sigma", "verdict"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("\n" + "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))
    for label, summary in verdicts.items():
        print(f"  {label}: {summary['verdict']}")
    print(f"{time.perf_counter() - started:.0f} s on {arguments.workers} workers")
    docs.table(header, rows)
    same, moved = verdicts.values()
    return docs.report_targets(
        [
            ("two seeds of one camera are consistent (within 3 sigma everywhere)", bool(same["consistent"])),
            ("the bumped camera is not consistent with it (the drift is found)", not moved["consistent"]),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
