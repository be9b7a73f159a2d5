#!/usr/bin/env python
"""Soak: a long dry-run acquisition on the built-in fake rig, watching time and memory.

A 2,000-frame session (a planned calibration's groups repeated) runs through the real
session code: GRBL driver on the GRBL simulator over a pseudo-terminal, the fake camera
rendering 640x512 frames with noise, the frame writer's PNGs and fsynced records. The
resident memory is sampled every 100 frames; growth is measured from frame 100 (when the
caches, the texture and the writer's queue are full) to the end, and every frame is checked
against its record at the end.

Target (exit code 1 when missed): memory growth under 50 MB after the first 100 frames, every
frame recorded once with a matching image.
Run: python benchmarks/soak.py [--frames 2000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads

from fakes.world import WorldCamera, default_world
from rig.acquisition.plan import acquire
from rig.config import RigConfig
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.records import SessionDirectory
from rig.session import create_session
from rig.storage import write_model_atomic

GROWTH_TARGET_MB = 50.0
WARM_UP_FRAMES = 100


def resident_mb() -> float:
    """The process's resident set now (not its peak), from /proc."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 2**20


def peak_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=2000)
    arguments, docs = _common.start(parser)
    if arguments.frames <= WARM_UP_FRAMES:
        parser.error(f"--frames must exceed the {WARM_UP_FRAMES}-frame warm-up")
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        world = default_world(11)
        world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.0, u0=319.5, v0=255.5)
        world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
        write_model_atomic(root / "world.json", world)
        config = RigConfig.model_validate(
            {
                "stage": {"driver": "fake-grbl", "settle_s": 0.0, "poll_interval_s": 0.005},
                "fake": {"world": str(root / "world.json"), "stage_speed_mm_s": 20000.0, "stage_acceleration_mm_s2": 1e6},
            }
        )
        planned = plan_selfcal(config.stage.axes, config.plan, groups=20, seed=5)
        groups: list = []
        while sum(len(g.positions()) for g in groups) < arguments.frames:
            groups.append(planned.groups[len(groups) % len(planned.groups)])
        plan = planned.model_copy(update={"groups": groups})
        frames = len(plan.steps())
        print(
            f"versions: {_common.versions()}; {frames} frames of 640x512 (8-bit, noise on), fake-grbl stage on the GRBL"
            " simulator over a pty, settle 0 s, seed 5"
        )
        samples: list[tuple[int, float, float]] = []
        started = time.monotonic()

        def sample(done: int, total: int, step) -> None:
            if done % 100 == 0 or done == total:
                samples.append((done, time.monotonic() - started, resident_mb()))

        session = create_session(root / "session", config, plan, dry_run=True)
        with open_rig(config, dry_run=True) as rig:
            status = acquire(session, plan, rig, sample)
        wall_s = time.monotonic() - started
        directory = SessionDirectory(root / "session")
        records = directory.frames()
        intact = [r.index for r in records] == list(range(frames))
        for record in records:
            directory.verify_image(record.image, record.sha256, f"frame {record.index}")
        print(f"\n{'frames':>7} {'elapsed s':>10} {'resident MB':>12}")
        for done, elapsed, resident in samples:
            print(f"{done:>7} {elapsed:>10.1f} {resident:>12.1f}")
    after_warm_up = next(resident for done, _, resident in samples if done >= WARM_UP_FRAMES)
    growth = samples[-1][2] - after_warm_up
    print(
        f"\nstatus {status}; {frames} frames in {wall_s:.1f} s ({1000 * wall_s / frames:.1f} ms a frame);"
        f" peak resident {peak_mb():.0f} MB; growth after frame {WARM_UP_FRAMES}: {growth:+.1f} MB"
    )
    docs.note(
        f"{frames} frames in {wall_s:.0f} s ({1000 * wall_s / frames:.1f} ms a frame); resident {after_warm_up:.0f} MB at frame"
        f" {WARM_UP_FRAMES}, {samples[-1][2]:.0f} MB at the end; peak {peak_mb():.0f} MB."
    )
    return docs.report_targets(
        [
            (
                f"memory growth after the first {WARM_UP_FRAMES} frames {growth:+.1f} MB < {GROWTH_TARGET_MB:g} MB",
                growth < GROWTH_TARGET_MB,
            ),
            (f"session {status}, {len(records)} of {frames} frames recorded once each, images matching", status == "complete" and intact),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
