#!/usr/bin/env python
"""Host-side cost of one move-wait-readback cycle for each stage driver, with its simulator
at unlimited speed: what the controller itself adds to every frame.

Targets (exit code 1 when missed), median of 200 cycles:
  GRBL over a pseudo-terminal < 5 ms; CiA 402 on python-can's virtual bus (3 drives, SDO)
  < 10 ms; Zaber ASCII over a pseudo-terminal (3 devices) < 10 ms.
Run: python benchmarks/stage_overhead.py [--cycles 200]
"""

from __future__ import annotations

import argparse
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from drivers.stage.cia402 import Cia402Axis, Cia402Stage
from drivers.stage.grbl import GrblStage
from drivers.stage.zaber import ZaberAxis, ZaberStage
from fakes.cia402_sim import Cia402Simulator
from fakes.grbl_sim import GrblSimulator
from fakes.zaber_sim import ZaberSimulator


def cycle_times(stage, targets) -> np.ndarray:
    times = []
    for target in targets:
        start = time.perf_counter()
        stage.move_to(target)
        times.append(time.perf_counter() - start)
    return np.array(times)


def random_targets(rng, count, low, high):
    return rng.uniform(low, high, size=(count, 3)).round(3)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cycles", type=int, default=200)
    arguments, docs = _common.start(parser)
    print(f"versions: {_common.versions()}; {arguments.cycles} cycles, settle time 0, seed 0")
    rng = np.random.default_rng(0)
    results = {}
    with GrblSimulator(instant=True) as sim, GrblStage(sim.port, settle_s=0.0, poll_interval_s=0.0005) as stage:
        stage.home()
        results["GRBL (pty)"] = (cycle_times(stage, random_targets(rng, arguments.cycles, -250, -1)), 5.0)
    cia_axes = [Cia402Axis(n, i, 1000.0, -200.0, 200.0, 1e3, 1e6) for n, i in (("x", 1), ("y", 2), ("z", 3))]
    bus = {"interface": "virtual", "channel": "stage-overhead"}
    with Cia402Simulator("stage-overhead", instant=True) as sim, Cia402Stage(bus, cia_axes, settle_s=0.0) as stage:
        stage.home()
        results["CiA 402 (virtual CAN, 3 drives)"] = (cycle_times(stage, random_targets(rng, arguments.cycles, -199, 199)), 10.0)
    axes = [ZaberAxis(n, d, 1, 0.0001, 0.0, 190.0, 1e6, 1e9) for n, d in (("x", 1), ("y", 2), ("z", 3))]
    with ZaberSimulator(speed=1e12, acceleration=1e15) as sim, ZaberStage(sim.port, axes, settle_s=0.0, poll_interval_s=0.0005) as stage:
        stage.home()
        results["Zaber ASCII (pty, 3 devices)"] = (cycle_times(stage, random_targets(rng, arguments.cycles, 1, 189)), 10.0)
    checks = []
    print(f"\n{'driver':<32}{'median ms':>10}{'p90 ms':>10}{'target ms':>10}")
    for name, (times, target) in results.items():
        median = 1000 * float(np.median(times))
        print(f"{name:<32}{median:>10.2f}{1000 * np.percentile(times, 90):>10.2f}{target:>10.1f}")
        checks.append((f"{name}: move-wait-readback median {median:.2f} ms < {target:g} ms", median < target))
    return docs.report_targets(checks)


if __name__ == "__main__":
    sys.exit(main())
