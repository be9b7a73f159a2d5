#!/usr/bin/env python
"""Paper 002's setup: stereo calibration from a waved wand, then a 301.44 mm bar measured.

Rig (paper 002 section 5): 512x512 cameras, 10 um pixels, 12 mm lenses (f = 1200 px), 2.6 m
baseline, converging (not symmetric); wand |AC| = 750.6 mm, AB = 2 BC; 300 wand poses on a
seeded free trajectory; marker centroids perturbed by Gaussian noise of 0.05, 0.1 and 0.3
px (the detector itself measures 0.08 px RMS on rendered frames, benchmarks nothing here).
The check bar (301.44 mm) is measured static (one pose, 500 noisy frames) and moving (500
poses), with the ES calibration, the bundle-adjusted one, and the TRUE calibration at the
same noise: the floor no calibration can beat. Printed beside the paper's Table 3.

Targets (exit code 1 when missed), medians over the seeds (default 10):
  at 0.1 px: bundle adjustment moving-bar std <= 1.05x the floor and |mean - 301.44| < 0.05 mm;
  ES moving-bar std <= 1.3x the floor; the ES under 10 s on one core.
Beside them, the tool a user would otherwise pick: OpenCV's stereoCalibrate on 20 rendered
views of a 9x6-corner checkerboard (100 mm squares) seen by both cameras, same rig, 1% read
noise, corners by findChessboardCorners + cornerSubPix.
Run: python benchmarks/wand_paper.py [--seeds 10] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np
from scipy.spatial.transform import Rotation

from calib.geometry.two_view import triangulate
from calib.wand.calibration import calibrate
from fakes.wand import BAR_LENGTH_MM, paper_rig, wand_trajectory

CHECK_BAR_MM = 301.44
NOISE_LEVELS = (0.05, 0.1, 0.3)
PAPER_TABLE3 = {"static mean": 302.2171, "static std": 0.0419, "moving mean": 301.5894, "moving std": 0.0813}


def project(rig, points):
    left, _ = rig.left.project(points)
    right, _ = rig.right.project(points)
    return left, right


def bar_lengths(K_left, K_right, R, T, left, right):
    A = triangulate(K_left, K_right, R, T, left[:, 0], right[:, 0])
    C = triangulate(K_left, K_right, R, T, left[:, 1], right[:, 1])
    return np.linalg.norm(A - C, axis=1)


def check_bar(rng, count, moving):
    centre = np.array([250.0, 0.0, 3600.0])
    if moving:
        centres = centre + rng.uniform(-250, 250, size=(count, 3))
        directions = Rotation.random(count, random_state=rng.integers(2**32)).apply([1.0, 0.0, 0.0])
    else:
        centres = np.tile(centre, (count, 1))
        directions = np.tile(np.array([0.9, 0.3, 0.3]) / np.linalg.norm([0.9, 0.3, 0.3]), (count, 1))
    return np.stack([centres - directions * CHECK_BAR_MM / 2, centres + directions * CHECK_BAR_MM / 2], axis=1)


def checkerboard_stereo(rig, rng):
    """(K_left, K_right, R, T) from cv2.stereoCalibrate on rendered board views, or None."""
    import cv2

    from fakes.render import Renderer
    from fakes.world import CheckerboardTexture, Mount, Photometry, Plane, World, WorldCamera

    board = CheckerboardTexture(square_mm=100.0, columns=10, rows=7)
    pattern = (board.columns - 1, board.rows - 1)
    worlds = []
    for camera in (rig.left, rig.right):
        model = WorldCamera(width_px=512, height_px=512, fu=camera.K[0, 0], fv=camera.K[1, 1], u0=camera.K[0, 2], v0=camera.K[1, 2])
        mount = Mount(rotation_deg=tuple(np.degrees(Rotation.from_matrix(camera.R).as_rotvec())), offset_mm=tuple(camera.centre_mm))
        plane = Plane(name="board", center_mm=(250.0, 0.0, 3600.0), size_mm=(1200.0, 900.0), texture=board)
        worlds.append(
            World(seed=int(rng.integers(1000)), camera=model, mount=mount, planes=[plane], photometry=Photometry(read_noise=0.01))
        )
    renderers = [Renderer(w) for w in worlds]
    object_points = np.zeros((pattern[0] * pattern[1], 3), np.float32)
    object_points[:, :2] = board.inner_corners_mm()
    objects, seen_left, seen_right = [], [], []
    attempts = 0
    while len(objects) < 20 and attempts < 200:
        attempts += 1
        axis = rng.normal(size=3) * [1, 1, 0.3]
        rotation = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(10, 40)))
        centre = np.array([250.0, 0.0, 3600.0]) + rng.uniform([-250, -150, -300], [250, 150, 300])
        corners = []
        for world, renderer in zip(worlds, renderers, strict=True):
            world.planes = [
                world.planes[0].model_copy(update={"center_mm": tuple(centre), "rotation_deg": tuple(np.degrees(rotation.as_rotvec()))})
            ]
            image = renderer.render(world)
            found, points = cv2.findChessboardCorners(image, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                break
            corners.append(cv2.cornerSubPix(image, points, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)))
        if len(corners) == 2:
            objects.append(object_points)
            seen_left.append(corners[0])
            seen_right.append(corners[1])
    if len(objects) < 8:
        return None
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    _, K_left, d_left, _, _ = cv2.calibrateCamera(objects, seen_left, (512, 512), None, None, flags=flags)
    _, K_right, d_right, _, _ = cv2.calibrateCamera(objects, seen_right, (512, 512), None, None, flags=flags)
    result = cv2.stereoCalibrate(
        objects, seen_left, seen_right, K_left, d_left, K_right, d_right, (512, 512), flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS
    )
    return result[1], result[3], result[5], result[6].ravel()


def trial(job):
    noise, seed = job
    rng = np.random.default_rng(seed)
    rig = paper_rig()
    wand = wand_trajectory(300, seed=seed, spread_mm=(350.0, 200.0, 400.0))
    left, right = project(rig, wand)
    left, right = left + rng.normal(0, noise, left.shape), right + rng.normal(0, noise, right.shape)
    inside = np.all((left > 0) & (left < 511) & (right > 0) & (right < 511), axis=(1, 2))
    left[~inside], right[~inside] = np.nan, np.nan
    start = time.perf_counter()
    sizes = [rig.left.size_px, rig.right.size_px]
    es = calibrate([left, right], BAR_LENGTH_MM, sizes, method="es", seed=seed)
    es_seconds = time.perf_counter() - start
    ba = calibrate([left, right], BAR_LENGTH_MM, sizes, method="ba", seed=seed)
    truth = (rig.left.K, rig.right.K, rig.R, rig.T)
    board = checkerboard_stereo(rig, rng)
    record = {"noise": noise, "seed": seed, "es_seconds": es_seconds}
    for motion in ("static", "moving"):
        bars = check_bar(rng, 500, motion == "moving")
        bar_left, bar_right = project(rig, bars)
        bar_left = bar_left + rng.normal(0, noise, bar_left.shape)
        bar_right = bar_right + rng.normal(0, noise, bar_right.shape)
        candidates = [("es", (*es.K, es.R[1], es.T[1])), ("ba", (*ba.K, ba.R[1], ba.T[1])), ("truth", truth)]
        if board is not None:
            candidates.append(("board", board))
        for name, calibration in candidates:
            lengths = bar_lengths(*calibration, bar_left, bar_right)
            record[f"{motion}.{name}"] = (lengths.mean(), lengths.std(), lengths.min(), lengths.max())
    estimates = [("es", *es.K), ("ba", *ba.K)] + ([("board", board[0], board[1])] if board is not None else [])
    for name, K_left, K_right in estimates:
        record[f"{name}.f_error"] = (K_left[0, 0] - 1200.0, K_right[0, 0] - 1200.0)
        record[f"{name}.pp_error"] = (
            np.linalg.norm(K_left[:2, 2] - rig.left.K[:2, 2]),
            np.linalg.norm(K_right[:2, 2] - rig.right.K[:2, 2]),
        )
    return record


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(parser)
    print(f"versions: {_common.versions()}; {arguments.seeds} seeds per noise level")
    jobs = [(noise, seed) for noise in NOISE_LEVELS for seed in range(arguments.seeds)]
    started = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(arguments.workers) as pool:
        records = pool.map(trial, jobs, chunksize=1)
    print(f"({time.perf_counter() - started:.0f} s)")
    targets = []
    print(
        "rows: es = paper 002's evolution strategy, ba = bundle adjustment, board = OpenCV stereoCalibrate on a"
        " rendered checkerboard, truth = the true calibration (the floor)"
    )
    print(
        f"\npaper Table 3 (real data): static mean {PAPER_TABLE3['static mean']} std {PAPER_TABLE3['static std']};"
        f" moving mean {PAPER_TABLE3['moving mean']} std {PAPER_TABLE3['moving std']} mm"
    )
    noise_rows = []
    for noise in NOISE_LEVELS:
        cell = [r for r in records if r["noise"] == noise]
        print(f"\nnoise {noise} px: check bar {CHECK_BAR_MM} mm, medians over {len(cell)} seeds (mean, std, min, max in mm)")
        for motion in ("static", "moving"):
            for name in ("es", "ba", "board", "truth"):
                values = [r[f"{motion}.{name}"] for r in cell if f"{motion}.{name}" in r]
                if values:
                    print(f"  {motion:<7}{name:<7}" + "".join(f"{v:>12.4f}" for v in np.median(values, axis=0)))
        floor = np.median([r["moving.truth"][1] for r in cell])
        ba_std = np.median([r["moving.ba"][1] for r in cell])
        es_std = np.median([r["moving.es"][1] for r in cell])
        ba_mean = np.median([r["moving.ba"][0] for r in cell])
        board_stds = [r["moving.board"][1] for r in cell if "moving.board" in r]
        focal_errors = {
            name: np.median(np.abs([r[f"{name}.f_error"] for r in cell if f"{name}.f_error" in r]))
            for name in ("es", "ba")
            if any(f"{name}.f_error" in r for r in cell)
        }
        noise_rows.append(
            [
                f"{noise}",
                f"{es_std:.3f}",
                f"{ba_std:.3f}",
                f"{np.median(board_stds):.3f}" if board_stds else "-",
                f"{floor:.3f}",
                f"{ba_mean:.3f}",
                f"{focal_errors.get('es', np.nan):.1f}",
                f"{focal_errors.get('ba', np.nan):.1f}",
            ]
        )
        for name in ("es", "ba", "board"):
            if not any(f"{name}.f_error" in r for r in cell):
                continue
            f_error = np.median(np.abs([r[f"{name}.f_error"] for r in cell if f"{name}.f_error" in r]), axis=0)
            pp_error = np.median([r[f"{name}.pp_error"] for r in cell if f"{name}.pp_error" in r], axis=0)
            print(
                f"  {name}: |f error| left/right {f_error[0]:.2f}/{f_error[1]:.2f} px; principal point error {pp_error[0]:.2f}/{pp_error[1]:.2f} px"
            )
        print(f"  moving std / floor: ES {es_std / floor:.3f}, BA {ba_std / floor:.3f}")
        if noise == 0.1:
            targets.append((f"BA moving std {ba_std:.4f} <= 1.05x floor {floor:.4f}", ba_std <= 1.05 * floor))
            targets.append(
                (f"BA moving |mean - {CHECK_BAR_MM}| = {abs(ba_mean - CHECK_BAR_MM):.4f} < 0.05 mm", abs(ba_mean - CHECK_BAR_MM) < 0.05)
            )
            targets.append((f"ES moving std {es_std:.4f} <= 1.3x floor", es_std <= 1.3 * floor))
    docs.table(
        [
            f"noise, px ({arguments.seeds} seeds, medians)",
            "moving check bar std, ES (mm)",
            "BA",
            "stereoCalibrate",
            "true calibration (floor)",
            f"BA mean (bar {CHECK_BAR_MM} mm)",
            "ES abs focal error (px)",
            "BA",
        ],
        noise_rows,
    )
    es_time = float(np.median([r["es_seconds"] for r in records]))
    targets.append((f"ES median {es_time:.1f} s < 10 s (one core per worker)", es_time < 10.0))
    return docs.report_targets(targets, "Targets")


if __name__ == "__main__":
    sys.exit(main())
