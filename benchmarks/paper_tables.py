#!/usr/bin/env python
"""Paper 000 section 5 reproduced: Tables 1-3 for the linear method and the refinement.

Protocol (the paper's): 1024x1024 image, fu = fv = 1000, s = 0.2, u0 = v0 = 0 (coordinates
centred on the image), 20 points per homography, uniform noise U(-a, a) on every coordinate
at levels a = 0.1 ... 1.5 px, 100 trials per level; Table 3 perturbs the angle between the
two translations of a group within 89-91 ... 85-95 degrees, with 5/8/10/15 groups and no
pixel noise (the paper's note: zero spread at exactly 90 degrees). The paper does not state
its geometry; this one is printed: one plane per group 800-1200 mm away, normal tilted up to
45 degrees, translations 100-300 mm in random orthogonal directions, points seen in all
three frames. The refinement is given the true (commanded) stage moves.

Targets (exit code 1 when missed):
  linear, 8 groups: RMS of every parameter <= the paper's Table 2, every noise level;
  refined, 8 groups, 1.0 px: RMS fu, fv < 10 px and every parameter <= 1.25x the
  Cramer-Rao bound of the same measurement model at the truth;
  linear solve (8 pairs, homographies given) median < 1 ms; refinement of 8 groups x 20
  points median < 0.5 s on one core.

Run: python benchmarks/paper_tables.py [--trials 100] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import PARAMETER_NAMES, DegenerateMotionError, NotPositiveDefiniteError, camera_matrix, linear_intrinsics
from calib.selfcal.refine import cramer_rao_covariance, fit_group_homographies, refine
from fakes.point_scene import simulate_motion_set

TRUTH = np.array([1000.0, 1000.0, 0.2, 0.0, 0.0])
BOUNDS = (-512.0, -512.0, 512.0, 512.0)
IMAGE_SIZE = (1024, 1024)
CENTER = (0.0, 0.0)
NOISE_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.5)
ANGLE_RANGES = ((89, 91), (88, 92), (87, 93), (86, 94), (85, 95))
GROUP_COUNTS = (5, 8, 10, 15)

# Paper 000, Table 1 (means) and Table 2 (RMS errors): fu, fv, s, u0, v0 per noise level.
PAPER_TABLE1 = {
    0.1: (999.620, 999.705, 0.535, 0.108, 0.117),
    0.2: (999.524, 999.627, -0.103, 0.694, -0.164),
    0.3: (997.178, 998.711, -0.145, 0.646, -2.838),
    0.4: (1000.014, 999.425, 1.089, -0.521, 0.972),
    0.6: (997.965, 998.322, -0.965, 1.072, -2.249),
    0.8: (999.079, 994.869, 1.826, 5.065, 7.403),
    1.0: (996.211, 993.771, -1.928, 5.782, 4.021),
    1.5: (1025.636, 986.579, 7.314, 19.065, 65.364),
}
PAPER_TABLE2 = {
    0.1: (4.420, 1.419, 1.629, 1.227, 6.690),
    0.2: (11.247, 3.839, 3.025, 3.036, 15.045),
    0.3: (16.233, 5.129, 4.891, 4.594, 23.082),
    0.4: (19.662, 6.172, 5.843, 5.909, 27.659),
    0.6: (31.783, 10.069, 11.292, 8.081, 41.883),
    0.8: (45.845, 16.051, 12.733, 12.589, 63.160),
    1.0: (51.048, 17.803, 15.346, 15.013, 70.404),
    1.5: (82.179, 29.546, 26.543, 31.442, 141.292),
}
# Table 3: RMS errors (fu, fv, s, u0, v0) per angle range and group count.
PAPER_TABLE3 = {
    (89, 91): {
        5: (68.675, 95.449, 89.769, 79.402, 93.204),
        8: (22.476, 20.111, 24.096, 20.059, 23.037),
        10: (14.833, 15.430, 15.750, 17.572, 15.660),
        15: (12.223, 12.137, 12.298, 11.282, 12.774),
    },
    (88, 92): {
        5: (76.504, 74.637, 76.964, 76.272, 96.948),
        8: (36.093, 36.193, 40.716, 37.052, 44.650),
        10: (28.332, 33.237, 34.825, 36.785, 32.760),
        15: (24.695, 19.735, 25.863, 29.878, 27.553),
    },
    (87, 93): {
        5: (116.353, 117.717, 137.267, 124.863, 131.662),
        8: (56.076, 54.311, 69.961, 63.049, 69.823),
        10: (51.361, 42.966, 49.458, 41.249, 50.069),
        15: (33.932, 37.355, 40.116, 36.142, 33.646),
    },
    (86, 94): {
        5: (134.559, 157.014, 157.637, 147.420, 181.170),
        8: (74.162, 77.104, 93.322, 101.423, 88.721),
        10: (62.798, 61.539, 66.006, 77.876, 81.984),
        15: (42.071, 54.406, 58.155, 58.146, 51.644),
    },
    (85, 95): {
        5: (146.971, 193.981, 186.325, 199.289, 163.040),
        8: (82.832, 100.698, 111.342, 98.310, 99.643),
        10: (88.394, 87.937, 104.461, 106.240, 94.143),
        15: (64.677, 77.262, 68.707, 81.448, 78.437),
    },
}


def solve_linear(homographies, **options):
    """(parameter errors, failure reason or None)."""
    try:
        solution = linear_intrinsics(homographies, **options)
    except DegenerateMotionError:
        return None, "ill-conditioned", None
    except NotPositiveDefiniteError:
        return None, "not positive definite", None
    return solution.parameters() - TRUTH, None, solution


def shift_to_corner(homographies):
    """The same homographies in pixel coordinates with the origin at the image corner."""
    T = np.array([[1.0, 0.0, 512.0], [0.0, 1.0, 512.0], [0.0, 0.0, 1.0]])
    return [[T @ H @ np.linalg.inv(T) for H in group] for group in homographies]


def noise_trial(job):
    noise, groups, seed = job
    scene = simulate_motion_set(camera_matrix(*TRUTH), BOUNDS, groups, seed=seed, points_per_group=20, noise_px=noise)
    homographies = fit_group_homographies(scene.groups)
    record = {"noise": noise, "groups": groups}
    record["linear"], record["failure"], linear = solve_linear(homographies, image_size=IMAGE_SIZE, image_center=CENTER)
    if linear is not None:
        start = time.perf_counter()
        refined = refine(scene.groups, seed=linear, homographies=homographies)
        record["refine_s"] = time.perf_counter() - start
        record["refined"] = refined.parameters() - TRUTH
    if groups == 5:
        # The same solve without the conditioning guard: what the paper's spread is made of.
        record["unguarded"], record["unguarded_failure"], _ = solve_linear(
            homographies, image_size=IMAGE_SIZE, image_center=CENTER, max_condition=np.inf
        )
    if groups == 8:
        planes = np.array([g.plane_normal / g.plane_distance_mm for g in scene.groups])
        points = [g.points_camera_mm[:, :2] / g.points_camera_mm[:, 2:3] for g in scene.groups]
        bound = cramer_rao_covariance(scene.groups, scene.K, scene.stage_to_camera, planes, points, noise / np.sqrt(3.0))
        record["crb_variance"] = np.diag(bound)
        if noise == 1.0:
            record["eigen"] = solve_linear(homographies, image_size=IMAGE_SIZE, image_center=CENTER, sigma_method="eigenvalues")[0]
            corner = shift_to_corner(homographies)
            errors, _, raw = solve_linear(corner, max_condition=1e12)
            if raw is not None:
                errors = raw.parameters() - TRUTH - [0, 0, 0, 512, 512]
            record["raw_corner"] = errors
            record["corner_normalised"] = solve_linear(corner, image_size=IMAGE_SIZE)[0]
            if record["corner_normalised"] is not None:
                record["corner_normalised"] = record["corner_normalised"] - [0, 0, 0, 512, 512]
    return record


def angle_trial(job):
    angles, groups, seed = job
    scene = simulate_motion_set(camera_matrix(*TRUTH), BOUNDS, groups, seed=seed, points_per_group=20, noise_px=0.0, angle_range_deg=angles)
    homographies = fit_group_homographies(scene.groups)
    record = {"angles": angles, "groups": groups}
    record["linear"], record["failure"], linear = solve_linear(homographies, image_size=IMAGE_SIZE, image_center=CENTER)
    if linear is not None:
        record["refined"] = refine(scene.groups, seed=linear, homographies=homographies).parameters() - TRUTH
    return record


def format_row(label, values, width=9):
    return f"{label:<28}" + "".join(f"{v:>{width}.3f}" if np.isfinite(v) else f"{'-':>{width}}" for v in values)


def header(label):
    return f"{label:<28}" + "".join(f"{name:>9}" for name in PARAMETER_NAMES)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100, help="trials per cell (the paper: 100)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=2026)
    arguments, docs = _common.start(parser)
    print(f"versions: {_common.versions()}")
    print(
        f"geometry: image {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} centred, K truth fu=fv=1000 s=0.2 u0=v0=0; one plane per group"
        " 800-1200 mm, tilt <= 45 deg; translations 100-300 mm; 20 points per homography; random stage-to-camera"
        f" rotation; uniform noise U(-a, a); {arguments.trials} trials per cell; seed {arguments.seed}"
    )
    seeds = np.random.SeedSequence(arguments.seed)
    trial_seeds = [int(s.generate_state(1)[0]) for s in seeds.spawn(arguments.trials)]
    noise_jobs = [(noise, groups, seed) for groups in (8, 5) for noise in NOISE_LEVELS for seed in trial_seeds]
    angle_jobs = [(angles, groups, seed) for angles in ANGLE_RANGES for groups in GROUP_COUNTS for seed in trial_seeds]
    started = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(arguments.workers) as pool:
        noise_records = pool.map(noise_trial, noise_jobs, chunksize=4)
        angle_records = pool.map(angle_trial, angle_jobs, chunksize=4)
    elapsed = time.perf_counter() - started
    targets: list[tuple[str, bool]] = []

    print("\nTables 1-2: noise, mean estimate and RMS error (this run beside the paper)")
    refused_with_5_groups = []
    for groups in (8, 5):
        print(f"\n-- {groups} groups --")
        for noise in NOISE_LEVELS:
            cell = [r for r in noise_records if r["groups"] == groups and r["noise"] == noise]
            linear = [r["linear"] for r in cell if r["linear"] is not None]
            refined = [r["refined"] for r in cell if "refined" in r]
            failures = [r["failure"] for r in cell if r["failure"]]
            print(
                f"noise {noise} px: {len(failures)} of {len(cell)} linear solves failed"
                + (f" ({', '.join(sorted(set(failures)))})" if failures else "")
            )
            print(header("  "))
            print(format_row("  paper mean (Table 1)", PAPER_TABLE1[noise]))
            print(format_row("  linear mean", np.mean(linear, axis=0) + TRUTH if linear else [np.nan] * 5))
            print(format_row("  refined mean", np.mean(refined, axis=0) + TRUTH if refined else [np.nan] * 5))
            print(format_row("  paper RMS (Table 2)", PAPER_TABLE2[noise]))
            linear_rms = _common.rms(linear)
            print(format_row("  linear RMS", linear_rms))
            print(format_row("  refined RMS", _common.rms(refined)))
            if groups == 5:
                refused_with_5_groups.append(f"{len(failures)} of {len(cell)}")
                unguarded = [r["unguarded"] for r in cell if r["unguarded"] is not None]
                indefinite = sum(1 for r in cell if r["unguarded_failure"])
                print(
                    format_row("  linear RMS, unguarded", _common.rms(unguarded))
                    + f"   (no refusal: {indefinite} not positive definite, {len(unguarded)} solved)"
                )
            if groups == 8:
                crb = np.sqrt(np.mean([r["crb_variance"] for r in cell], axis=0))
                print(format_row("  Cramer-Rao bound", crb))
                targets.append((f"linear 8 groups RMS <= Table 2 at {noise} px", bool(np.all(linear_rms <= PAPER_TABLE2[noise]))))
                if noise == 1.0:
                    refined_rms = _common.rms(refined)
                    ratio = refined_rms / crb
                    print(format_row("  refined RMS / bound", ratio))
                    docs.table(
                        [f"8 groups, 1.0 px noise, {len(cell)} trials: RMS error, px", *PARAMETER_NAMES],
                        [
                            ["paper, Table 2", *(f"{v:.2f}" for v in PAPER_TABLE2[noise])],
                            ["linear", *(f"{v:.2f}" for v in linear_rms)],
                            ["refined", *(f"{v:.2f}" for v in refined_rms)],
                            ["Cramer-Rao bound", *(f"{v:.2f}" for v in crb)],
                            ["refined / bound", *(f"{v:.2f}" for v in ratio)],
                        ],
                    )
                    targets.append(("refined 8 groups RMS fu, fv < 10 px at 1.0 px", bool(np.all(refined_rms[:2] < 10))))
                    targets.append(("refined 8 groups RMS <= 1.25x Cramer-Rao bound at 1.0 px", bool(np.all(ratio <= 1.25))))
                    if failures:
                        targets.append(("no failed linear solve with 8 groups at 1.0 px", False))

    docs.table(
        ["5 groups: linear solves refused as ill-conditioned, by noise (px)", *(f"{noise}" for noise in NOISE_LEVELS)],
        [["refused", *refused_with_5_groups]],
    )
    one_px = [r for r in noise_records if r["groups"] == 8 and r["noise"] == 1.0]
    print("\nWhat the design choices buy (8 groups, 1.0 px): linear estimate, mean error and RMS error")
    print(header("  "))
    for key, label in (
        ("linear", "sigma from minors (used)"),
        ("eigen", "sigma = median eigenvalue"),
        ("corner_normalised", "corner origin, normalised"),
        ("raw_corner", "corner origin, raw pixels"),
    ):
        values = [r[key] for r in one_px if r.get(key) is not None]
        print(format_row(f"  {label} mean", np.mean(values, axis=0) if values else [np.nan] * 5))
        print(format_row(f"  {label} RMS", _common.rms(values)) + f"   ({len(values)} solved)")
    used = _common.rms([r["linear"] for r in one_px if r["linear"] is not None])
    raw = _common.rms([r["raw_corner"] for r in one_px if r.get("raw_corner") is not None])
    eigen = _common.rms([r["eigen"] for r in one_px if r.get("eigen") is not None])
    print(
        f"  raw pixels / normalised RMS (mean over parameters): {np.mean(raw / used):.1f}x;"
        f" eigenvalue / minors: {np.mean(eigen / used):.1f}x"
    )
    docs.table(
        ["the linear method's design choices, 8 groups, 1.0 px", "RMS error / the design used (mean over parameters)"],
        [
            ["sigma from the median eigenvalue, not the minors", f"{np.mean(eigen / used):.1f}x"],
            ["raw pixels with the corner origin", f"{np.mean(raw / used):.1f}x"],
        ],
    )

    print("\nTable 3: angle within a group perturbed, no pixel noise; RMS error (paper / linear / refined)")
    for angles in ANGLE_RANGES:
        print(f"\nangles {angles[0]}-{angles[1]} deg")
        print(f"{'':<10}" + "".join(f"{name:>24}" for name in PARAMETER_NAMES) + f"{'failed':>8}")
        for groups in GROUP_COUNTS:
            cell = [r for r in angle_records if r["groups"] == groups and r["angles"] == angles]
            linear = _common.rms([r["linear"] for r in cell if r["linear"] is not None])
            refined = _common.rms([r["refined"] for r in cell if "refined" in r])
            paper = PAPER_TABLE3[angles][groups]
            cells = "".join(f"{p:>8.1f}{lin:>8.1f}{f:>8.3f}" for p, lin, f in zip(paper, linear, refined, strict=True))
            print(f"{groups:>3} groups" + cells + f"{sum(1 for r in cell if r['failure']):>8}")

    timing_scene = simulate_motion_set(camera_matrix(*TRUTH), BOUNDS, 8, seed=arguments.seed, noise_px=1.0)
    timing_homographies = fit_group_homographies(timing_scene.groups)
    solve_times = []
    for _ in range(300):
        start = time.perf_counter()
        linear_intrinsics(timing_homographies, image_size=IMAGE_SIZE, image_center=CENTER)
        solve_times.append(time.perf_counter() - start)
    linear_ms = 1000 * float(np.median(solve_times))
    refine_s = float(np.median([r["refine_s"] for r in one_px if "refine_s" in r]))
    print(
        f"\nTiming (one core): linear solve, 8 pairs, median {linear_ms:.3f} ms;"
        f" refinement 8 groups x 20 points, median {refine_s * 1000:.0f} ms"
    )
    targets.append((f"linear solve of 8 pairs, median {linear_ms:.2f} ms < 1 ms", linear_ms < 1.0))
    targets.append((f"refinement of 8 groups x 20 points, median {1000 * refine_s:.0f} ms < 0.5 s", refine_s < 0.5))

    return docs.report_targets(targets, f"Targets ({elapsed:.0f} s of trials on {arguments.workers} workers)")


if __name__ == "__main__":
    sys.exit(main())
