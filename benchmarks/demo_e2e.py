#!/usr/bin/env python
"""`rig demo` end to end on the built-in fake rig: wall time, accuracy, controller overhead.

Targets (exit code 1 when missed), over 5 seeds:
  `rig demo` (8 groups, 1024x1024) finishes in under 20 s wall on 2 cores (median);
  refined fu and fv within 0.1% of the truth (median of the absolute errors);
  the controller's own overhead per frame under 10 ms (median): the acquisition's time per
  frame less the simulated motion (the driver's move_to) and the render (the grab).
Run: python benchmarks/demo_e2e.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from rig.acquisition.plan import acquire
from rig.config import FakeRigConfig, RigConfig
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.session import create_session


def overhead_per_frame_ms(seed: int) -> float:
    """Time per frame spent outside move_to and grab, measured on the live objects."""
    config = RigConfig(fake=FakeRigConfig(seed=seed))
    plan = plan_selfcal(config.stage.axes, config.plan, seed=seed)
    with tempfile.TemporaryDirectory() as folder, open_rig(config, dry_run=True) as rig:
        session = create_session(Path(folder) / "s", config, plan, dry_run=True)
        spent = {"device": 0.0}
        move, grab = rig.stage.move_to, rig.camera.grab

        def timed(function):
            def wrapper(*args, **kwargs):
                start = time.perf_counter()
                try:
                    return function(*args, **kwargs)
                finally:
                    spent["device"] += time.perf_counter() - start

            return wrapper

        rig.stage.home()
        rig.stage.move_to, rig.camera.grab = timed(move), timed(grab)
        start = time.perf_counter()
        acquire(session, plan, rig)
        total = time.perf_counter() - start
    return 1000.0 * (total - spent["device"]) / len(plan.steps())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    arguments, docs = _common.start(parser)
    print(
        f"versions: {_common.versions()}; fake rig: default world (1024x1024, f=1000, skew 0.2), GRBL simulator at 2000 mm/s, 20000 mm/s^2"
    )
    walls, errors, overheads = [], [], []
    seed_rows: list[list[str]] = []
    print(f"{'seed':>6}{'wall s':>10}{'fu err %':>12}{'fv err %':>12}{'overhead ms/frame':>20}")
    for seed in range(arguments.seeds):
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            result = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    "from rig.cli import app; app()",
                    "demo",
                    "--json",
                    "--seed",
                    str(seed),
                    "--out",
                    str(Path(folder) / "demo"),
                ],
                capture_output=True,
                text=True,
                timeout=300,
            )
            wall = time.perf_counter() - start
        if result.returncode != 0:
            print(result.stderr)
            return 1
        report = json.loads(result.stdout)
        error = [abs(report[n] - report["truth"][n]) / report["truth"][n] for n in ("fu", "fv")]
        overhead = overhead_per_frame_ms(seed)
        walls.append(wall)
        errors.append(error)
        overheads.append(overhead)
        print(f"{seed:>6}{wall:>10.1f}{100 * error[0]:>12.5f}{100 * error[1]:>12.5f}{overhead:>20.2f}")
        seed_rows.append([str(seed), f"{wall:.1f}", f"{100 * error[0]:.5f}", f"{100 * error[1]:.5f}", f"{overhead:.2f}"])
    wall, error, overhead = float(np.median(walls)), np.median(errors, axis=0), float(np.median(overheads))
    targets = [
        (f"demo wall time median {wall:.1f} s < 20 s", wall < 20.0),
        (f"refined fu, fv median errors {100 * error[0]:.5f}%, {100 * error[1]:.5f}% <= 0.1%", bool(np.all(error <= 1e-3))),
        (f"controller overhead median {overhead:.2f} ms/frame < 10 ms", overhead < 10.0),
    ]
    docs.table(["seed", "rig demo wall time, s", "fu error, %", "fv error, %", "controller overhead, ms a frame"], seed_rows)
    return docs.report_targets(targets, "Targets")


if __name__ == "__main__":
    sys.exit(main())
