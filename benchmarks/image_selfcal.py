#!/usr/bin/env python
"""Self-calibration from rendered frames, beside OpenCV's checkerboard calibration.

Two cameras: the paper's (1024x1024, fu = fv = 1000, s = 0.2, principal point at the image
centre, no distortion) and a realistic one (1920x1200, f = 1400, principal point off
centre, mild radial-tangential distortion). Self-calibration: 8 groups of 2 orthogonal
stage moves (100-250 mm, random directions with observability figure >= 0.15, base
positions within +-100 mm) facing a textured wall 1000 mm away tilted 20 degrees, the
mount rotated up to 5 degrees; 24 frames. Checkerboard: the same camera and photometry,
24 frames of an 11x8-corner board (30 mm squares) filling about 60% of the image width,
tilted 20-45 degrees about random axes, placed over the image; corners by
findChessboardCorners + cornerSubPix, then calibrateCamera. Both estimate k1, k2, p1, p2.
Photometry: a lab camera's (fakes.world.REALISTIC_PHOTOMETRY: vignetting 47 % darker in the
corners, defocus that follows depth, dust on the sensor, shot and read noise), 8-bit.

Targets (exit code 1 when missed), medians over the seeds (default 20):
  paper camera: refined |fu|, |fv| errors <= 0.1% and |u0|, |v0| errors <= 1 px;
  realistic camera: refined error <= 2x the checkerboard's, for fu, fv, u0 and v0;
  render of a 1024x1024 frame <= 60 ms on one core (median of 20), the plain camera (the
  realistic one's time printed beside it).

Run: python benchmarks/image_selfcal.py [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from calib.selfcal.sequence import calibrate_sequence
from fakes.point_scene import project
from fakes.render import Renderer
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import CheckerboardTexture, Mount, Photometry, Plane, World, WorldCamera, default_world, realistic_photometry

CAMERAS = {
    "paper": WorldCamera(width_px=1024, height_px=1024, fu=1000.0, fv=1000.0, skew=0.2, u0=511.5, v0=511.5),
    "realistic": WorldCamera(
        width_px=1920,
        height_px=1200,
        fu=1400.0,
        fv=1400.0,
        skew=0.0,
        u0=968.2,
        v0=591.7,
        distortion=(-0.06, 0.015, 0.0004, -0.0003, 0.0),
    ),
}
PHOTOMETRY = realistic_photometry()  # fakes.world.REALISTIC_PHOTOMETRY: what a lab camera adds
# The render-time target is the renderer's own: the plain camera (shot and read noise); the
# realistic one's defocus that follows depth adds blurs blended per pixel, printed beside it.
PLAIN_PHOTOMETRY = Photometry(bit_depth=8, read_noise=0.01, shot_noise=True, full_well_e=20000.0)
BOARD = CheckerboardTexture(square_mm=30.0, columns=12, rows=9)
PATTERN = (BOARD.columns - 1, BOARD.rows - 1)
NAMES = ("fu", "fv", "skew", "u0", "v0")
GROUPS = 8


def truth(camera: WorldCamera) -> np.ndarray:
    return np.array([camera.fu, camera.fv, camera.skew, camera.u0, camera.v0])


def self_calibration(camera_name: str, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    world = default_world(seed)
    world.camera = CAMERAS[camera_name]
    world.photometry = PHOTOMETRY
    world.mount = Mount(rotation_deg=tuple(Rotation.random(random_state=seed).as_rotvec() / np.pi * 5.0))
    plans = random_translation_groups(GROUPS, seed=rng)
    started = time.perf_counter()
    frames = render_sequence(world, plans)
    rendered = time.perf_counter()
    result = calibrate_sequence(frames, with_distortion=True)
    return {
        "linear": result.linear.parameters() - truth(world.camera),
        "refined": result.refined.parameters() - truth(world.camera),
        "std": np.array([result.refined.std[n] for n in NAMES]),
        "rms_px": result.refined.rms_px,
        "rejected": result.frames_rejected,
        "render_s": (rendered - started) / len(frames),
        "calibrate_s": time.perf_counter() - rendered,
    }


def board_pose(rng: np.random.Generator, camera: WorldCamera) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, centre) of the board in camera coordinates: about 60% of the image width,
    tilted 20-45 degrees about a random axis, rolled at random, centred anywhere over the
    middle 60% of the image, and redrawn until the whole board with its margin is in view
    (as a careful person would hold it)."""
    board_width = BOARD.columns * BOARD.square_mm
    half = np.array([(BOARD.columns + 2) * BOARD.square_mm, (BOARD.rows + 2) * BOARD.square_mm]) / 2
    outline = np.array([[-half[0], -half[1]], [half[0], -half[1]], [half[0], half[1]], [-half[0], half[1]]])
    size = np.array([camera.width_px, camera.height_px])
    while True:
        distance = camera.fu * board_width / (0.6 * camera.width_px) * rng.uniform(0.9, 1.15)
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt = Rotation.from_rotvec(np.radians(rng.uniform(20, 45)) * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]))
        rotation = (tilt * Rotation.from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)])).as_matrix()
        pixel = rng.uniform(0.2 * size, 0.8 * size)
        centre = np.array([(pixel[0] - camera.u0) / camera.fu, (pixel[1] - camera.v0) / camera.fv, 1.0]) * distance
        corners = centre + outline @ rotation[:, :2].T
        projected = project(camera.K, corners, np.asarray(camera.distortion))
        if np.all(corners[:, 2] > 0) and np.all(projected > 10) and np.all(projected < size - 10):
            return rotation, centre


def checkerboard_calibration(camera_name: str, seed: int) -> dict:
    camera = CAMERAS[camera_name]
    rng = np.random.default_rng(10_000 + seed)
    plane = Plane(name="board", center_mm=(0, 0, 1000), size_mm=((BOARD.columns + 2) * 30.0, (BOARD.rows + 2) * 30.0), texture=BOARD)
    world = World(seed=seed, camera=camera, planes=[plane], photometry=PHOTOMETRY)
    renderer = Renderer(world)
    object_points = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    object_points[:, :2] = BOARD.inner_corners_mm()
    all_object, all_image = [], []
    frames = 0
    while frames < GROUPS * 3:
        rotation, centre = board_pose(rng, camera)
        world.planes = [
            plane.model_copy(
                update={"center_mm": tuple(centre), "rotation_deg": tuple(np.degrees(Rotation.from_matrix(rotation).as_rotvec()))}
            )
        ]
        image = renderer.render(world)
        frames += 1
        found, corners = cv2.findChessboardCorners(image, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            continue
        corners = cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        all_object.append(object_points)
        all_image.append(corners)
    size = (camera.width_px, camera.height_px)
    rms, K, _, _, _ = cv2.calibrateCamera(all_object, all_image, size, None, None, flags=cv2.CALIB_FIX_K3)
    estimate = np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]])
    return {"error": estimate - truth(camera), "detected": len(all_object), "rms_px": rms}


def job(arguments):
    camera_name, seed = arguments
    cv2.setNumThreads(1)
    return camera_name, seed, self_calibration(camera_name, seed), checkerboard_calibration(camera_name, seed)


def render_speed(photometry: Photometry) -> float:
    cv2.setNumThreads(1)
    world = default_world(0)
    world.photometry = photometry
    renderer = Renderer(world)
    times = []
    for step in range(21):
        start = time.perf_counter()
        renderer.render(world, (step * 5.0, 0.0, 0.0))
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times[1:]))


def row(label, values):
    return f"  {label:<34}" + "".join(f"{v:>10.4f}" if np.isfinite(v) else f"{'-':>10}" for v in values)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(parser)
    print(f"versions: {_common.versions()}")
    for name, camera in CAMERAS.items():
        print(f"camera {name}: {camera.model_dump()}")
    print(f"photometry: {PHOTOMETRY.model_dump()}; {arguments.seeds} seeds")
    started = time.perf_counter()
    jobs = [(name, seed) for name in CAMERAS for seed in range(arguments.seeds)]
    with multiprocessing.get_context("fork").Pool(arguments.workers) as pool:
        results = pool.map(job, jobs, chunksize=1)
    elapsed = time.perf_counter() - started
    targets = []
    table_rows = []
    for name, camera in CAMERAS.items():
        mine = [r for r in results if r[0] == name]
        linear = np.median([np.abs(r[2]["linear"]) for r in mine], axis=0)
        refined = np.median([np.abs(r[2]["refined"]) for r in mine], axis=0)
        std = np.median([r[2]["std"] for r in mine], axis=0)
        board = np.median([np.abs(r[3]["error"]) for r in mine], axis=0)
        print(f"\n{name} camera: median absolute error over {len(mine)} seeds (px)")
        print(f"  {'':<34}" + "".join(f"{n:>10}" for n in NAMES))
        print(row("self-calibration, linear", linear))
        print(row("self-calibration, refined", refined))
        print(row("self-calibration, reported 1-sigma", std))
        print(row("checkerboard (calibrateCamera)", board))
        # OpenCV does not estimate skew, so its skew error is the truth's and no ratio is shown.
        ratio = np.divide(refined, board, out=np.full(5, np.nan), where=board > 0)
        ratio[2] = np.nan
        print(row("refined / checkerboard", ratio))
        for label, values in (
            ("self-calibration, linear", linear),
            ("self-calibration, refined", refined),
            ("reported 1-sigma (median)", std),
            ("checkerboard", board),
            ("refined / checkerboard", ratio),
        ):
            table_rows.append([name, label, *(f"{v:.3g}" if np.isfinite(v) else "-" for v in values)])
        calibration_s = np.median([r[2]["calibrate_s"] for r in mine])
        docs.note(
            f"{name} camera: the self-calibration of {GROUPS * 3} frames took {calibration_s:.1f} s (median), workers sharing the cores."
        )
        print(
            f"  refined RMS reprojection {np.median([r[2]['rms_px'] for r in mine]):.3f} px;"
            f" checkerboard RMS {np.median([r[3]['rms_px'] for r in mine]):.3f} px,"
            f" boards detected {np.median([r[3]['detected'] for r in mine]):.0f} of {GROUPS * 3};"
            f" self-cal frames rejected {sum(r[2]['rejected'] for r in mine)};"
            f" render {1000 * np.median([r[2]['render_s'] for r in mine]):.0f} ms/frame,"
            f" calibration {np.median([r[2]['calibrate_s'] for r in mine]):.1f} s"
        )
        if name == "paper":
            relative = refined[:2] / truth(camera)[:2]
            print(f"  refined fu, fv relative error: {100 * relative[0]:.4f}%, {100 * relative[1]:.4f}%")
            targets.append(("paper camera: refined fu, fv within 0.1%", bool(np.all(relative <= 1e-3))))
            targets.append(("paper camera: refined u0, v0 within 1 px", bool(np.all(refined[3:] <= 1.0))))
        else:
            chosen = [0, 1, 3, 4]
            targets.append(("realistic camera: refined <= 2x checkerboard (fu, fv, u0, v0)", bool(np.all(ratio[chosen] <= 2.0))))
    docs.table([f"camera ({arguments.seeds} seeds)", "median absolute error, px", *NAMES], table_rows)
    speed, realistic_speed = render_speed(PLAIN_PHOTOMETRY), render_speed(PHOTOMETRY)
    print(f"\nrender, 1024x1024 default world, one core: median {speed:.1f} ms (with the realistic photometry {realistic_speed:.1f} ms)")
    targets.append((f"render 1024x1024, median {speed:.1f} ms <= 60 ms on one core", speed <= 60.0))
    return docs.report_targets(targets, f"Targets ({elapsed:.0f} s on {arguments.workers} workers)")


if __name__ == "__main__":
    sys.exit(main())
