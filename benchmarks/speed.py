#!/usr/bin/env python
"""Speed: the calibration, the acquisition and the CLI against their targets, side by side.

Issue 15's targets, measured in one run: the calibration against OpenCV's checkerboard
pipeline, its growth with the number of frames, the dry-run acquisition against the stage's
physical bound, and the CLI's start-up.

1. The paper's camera (1024x1024, f = 1000, skew 0.2), the default world, 8 groups (24 frames)
   rendered in memory: ``calib.selfcal.sequence.calibrate_sequence`` against OpenCV's
   checkerboard pipeline (findChessboardCorners + cornerSubPix + calibrateCamera) on 24
   rendered views of an 11x8-corner board with the same camera and noise; time per frame,
   ratio. Target: within 10x.
2. The same calibration of 32 groups (96 frames) against 8 (24). Target: under 4x the time.
3. ``rig acquire --dry-run``'s work (open the rig, acquire an 8-group plan on the fake rig,
   homed beforehand) against the physical bound: the simulated stage's own time for every move
   it made (trapezoidal profiles, approach overshoots included) plus the settle after each
   frame. Target: within 1.1x.
4. ``rig --help`` as a process, median of 5. Target: under 0.3 s.
Not measured yet (issue 15): whole processes against OpenCV's (target 3x), and peak memory at
96 x 2048^2 (target 300 MiB).

Run: python benchmarks/speed.py
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import cv2
import numpy as np
from image_selfcal import BOARD, PATTERN, PHOTOMETRY, board_pose
from scipy.spatial.transform import Rotation

from calib.selfcal.sequence import calibrate_sequence
from fakes.render import Renderer
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import CameraModel, Plane, World, default_world
from rig.config import FakeRigConfig, RigConfig
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.session import acquire, create_session

CAMERA = CameraModel(width_px=1024, height_px=1024, fu=1000.0, fv=1000.0, skew=0.2, u0=511.5, v0=511.5)


def selfcal_seconds(groups: int, seed: int = 0) -> float:
    world = default_world(seed)
    world.camera, world.photometry = CAMERA, PHOTOMETRY
    frames = render_sequence(world, random_translation_groups(groups, seed=np.random.default_rng(seed)))
    start = time.perf_counter()
    calibrate_sequence(frames, with_distortion=True)
    return time.perf_counter() - start


def checkerboard_seconds(views: int, seed: int = 0) -> float:
    """OpenCV's pipeline on ``views`` rendered board views (rendering not timed)."""
    rng = np.random.default_rng(10_000 + seed)
    plane = Plane(name="board", center_mm=(0, 0, 1000), size_mm=((BOARD.columns + 2) * 30.0, (BOARD.rows + 2) * 30.0), texture=BOARD)
    world = World(seed=seed, camera=CAMERA, planes=[plane], photometry=PHOTOMETRY)
    renderer = Renderer(world)
    images = []
    for _ in range(views):
        rotation, centre = board_pose(rng, CAMERA)
        rotvec = tuple(np.degrees(Rotation.from_matrix(rotation).as_rotvec()))
        world.planes = [plane.model_copy(update={"center_mm": tuple(centre), "rotation_deg": rotvec})]
        images.append(renderer.render(world))
    object_points = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    object_points[:, :2] = BOARD.inner_corners_mm()
    start = time.perf_counter()
    found_points = []
    for image in images:
        found, corners = cv2.findChessboardCorners(image, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
            found_points.append(cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), criteria))
    cv2.calibrateCamera([object_points] * len(found_points), found_points, (1024, 1024), None, None, flags=cv2.CALIB_FIX_K3)
    return time.perf_counter() - start


def acquisition_against_bound(groups: int = 8, seed: int = 0) -> tuple[float, float]:
    """(wall s of opening the rig and acquiring, physical bound s)."""
    config = RigConfig(fake=FakeRigConfig(seed=seed))
    plan = plan_selfcal(config.stage.axes, config.plan, groups=groups, seed=seed)
    with tempfile.TemporaryDirectory() as folder:
        session = create_session(Path(folder) / "s", config, plan, dry_run=True)
        start = time.perf_counter()
        with open_rig(config, dry_run=True) as rig:
            homing_started = time.perf_counter()
            rig.stage.home()
            homing_s = time.perf_counter() - homing_started
            motion_before = rig.simulator.motion_s
            status = acquire(session, plan, rig)
            motion_s = rig.simulator.motion_s - motion_before
        wall = time.perf_counter() - start - homing_s
    assert status == "complete"
    return wall, motion_s + len(plan.steps()) * config.stage.settle_s


def help_seconds(runs: int = 5) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "from rig.cli import app; app()", "--help"], capture_output=True, check=True, timeout=60)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    _, docs = _common.start(parser)
    print(f"versions: {_common.versions()}; one process, one BLAS thread, OpenCV on one thread; seed 0")
    cv2.setNumThreads(1)
    selfcal_24 = selfcal_seconds(8)
    board_24 = checkerboard_seconds(24)
    selfcal_96 = selfcal_seconds(32)
    acquisition_s, bound_s = acquisition_against_bound()
    help_s = help_seconds()
    rows = [
        ("self-calibration, 24 x 1024^2, per frame (s)", f"{selfcal_24 / 24:.3f}", ""),
        ("checkerboard pipeline, 24 x 1024^2, per frame (s)", f"{board_24 / 24:.3f}", ""),
        ("self-calibration / checkerboard, in memory", f"{selfcal_24 / board_24:.1f}x", "10x"),
        ("self-calibration, 96 frames / 24 frames", f"{selfcal_96 / selfcal_24:.2f}x", "4x"),
        (
            "dry-run acquisition / physical bound, 8 groups 1024^2",
            f"{acquisition_s / bound_s:.2f}x ({acquisition_s:.1f} s / {bound_s:.1f} s)",
            "1.1x",
        ),
        ("rig --help, median of 5 (s)", f"{help_s:.2f}", "0.3"),
    ]
    print()
    for label, value, target in rows:
        print(f"  {label:<58}{value:>24}   {('target ' + target) if target else ''}")
    docs.table(["measure", "this run", "target"], [list(row) for row in rows])
    return docs.report_targets(
        [
            (
                f"self-calibration within 10x of OpenCV's checkerboard pipeline in memory ({selfcal_24 / board_24:.1f}x)",
                selfcal_24 / board_24 <= 10,
            ),
            (f"96 frames calibrate in under 4x the time of 24 ({selfcal_96 / selfcal_24:.2f}x)", selfcal_96 / selfcal_24 < 4),
            (f"dry-run acquisition within 1.1x of the physical bound ({acquisition_s / bound_s:.2f}x)", acquisition_s / bound_s <= 1.1),
            (f"rig --help under 0.3 s ({help_s:.2f} s)", help_s < 0.3),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
