#!/usr/bin/env python
"""Do the reported error bars hold? The 1-sigma the refinement reports, against the actual
spread of its estimates over seeded repeats of one geometry with fresh noise.

Point level: the realistic camera (1920x1200, f = 1400, principal point off centre,
k1 = -0.06, k2 = 0.015, small tangential terms), 8 groups of 2 orthogonal moves, 40 points
per group, Gaussian pixel noise 0.1 px, one fixed geometry (seed 7), repeats differ only in
the noise. Rendered: the demo's camera and world (1024x1024, f = 1000, skew 0.2, textured
wall 1000 mm away, 8 groups, 24 frames, 1% read noise and shot noise, 8-bit), one fixed
plan and texture, repeats differ only in the sensor noise; distortion estimated.

For each parameter: ratio = (standard deviation of the estimates over the repeats, or for
fresh scenes the RMS error against the truth) / (RMS of the reported 1-sigma). Targets:
0.8 <= ratio <= 1.25 for fu, fv, skew, u0, v0 and the distortion terms, at the point level
and for rendered sessions of fresh scenes (a new texture, plan and noise each: what a user's
next session is); exit code 1 when missed. The same scene with fresh sensor noise is printed
for information: its spread is the noise alone, while the reported 1-sigma also covers the
scene-fixed tracking error. With 50 repeats a ratio itself is known to about +-10%.

Run: python benchmarks/uncertainty_check.py [--point-repeats 200] [--rendered-repeats 50] [--same-scene-repeats 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import camera_matrix
from calib.selfcal.refine import Observations, refine
from calib.selfcal.sequence import calibrate_sequence
from fakes.point_scene import simulate_motion_set
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import Photometry, default_world

NAMES = ("fu", "fv", "skew", "u0", "v0", "k1", "k2", "p1", "p2")
REALISTIC_K = camera_matrix(1400.0, 1400.0, 0.0, 968.2, 591.7)
REALISTIC_DISTORTION = np.array([-0.06, 0.015, 0.0004, -0.0003])
POINT_NOISE_PX = 0.1
GEOMETRY_SEED = 7
LOW, HIGH = 0.8, 1.25


def _scene():
    return simulate_motion_set(REALISTIC_K, (0, 0, 1919, 1199), 8, seed=GEOMETRY_SEED, points_per_group=40, distortion=REALISTIC_DISTORTION)


def point_repeat(seed: int) -> tuple[np.ndarray, np.ndarray]:
    scene = _scene()
    rng = np.random.default_rng(1000 + seed)
    groups = [
        Observations(
            g.true_base_points + rng.normal(0, POINT_NOISE_PX, g.true_base_points.shape),
            g.true_moved_points + rng.normal(0, POINT_NOISE_PX, g.true_moved_points.shape),
            g.moves_mm,
        )
        for g in scene.groups
    ]
    solution = refine(groups, seed=scene.K, with_distortion=True)
    estimate = np.concatenate([solution.parameters(), solution.distortion])
    return estimate, np.array([solution.std[n] for n in NAMES])


def rendered_repeat(seed: int, fresh_scene: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """One rendered calibration: the same texture and plan with fresh sensor noise, or with
    ``fresh_scene`` a new texture, plan and noise (what a user's next session is)."""
    world = default_world(seed if fresh_scene else 0)
    world.photometry = Photometry(bit_depth=8, read_noise=0.01, shot_noise=True, full_well_e=20000.0)
    world.seed = 500 + seed
    frames = render_sequence(world, random_translation_groups(8, seed=seed if fresh_scene else GEOMETRY_SEED))
    result = calibrate_sequence(frames, with_distortion=True)
    estimate = np.concatenate([result.refined.parameters(), result.refined.distortion])
    return estimate, np.array([result.refined.std[n] for n in NAMES])


def rendered_scene_repeat(seed: int) -> tuple[np.ndarray, np.ndarray]:
    return rendered_repeat(seed, fresh_scene=True)


DEMO_TRUTH = np.array([1000.0, 1000.0, 0.2, 511.5, 511.5, 0.0, 0.0, 0.0, 0.0])


def error_ratios(outcomes: list[tuple[np.ndarray, np.ndarray]], truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RMS error against the truth, RMS reported sigma, and the RMS of the normalised errors."""
    errors = np.array([e for e, _ in outcomes]) - truth
    reported = np.array([s for _, s in outcomes])
    return np.sqrt(np.mean(errors**2, axis=0)), np.sqrt(np.mean(reported**2, axis=0)), np.sqrt(np.mean((errors / reported) ** 2, axis=0))


def ratios(outcomes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    estimates = np.array([e for e, _ in outcomes])
    reported = np.array([s for _, s in outcomes])
    spread = estimates.std(axis=0, ddof=1)
    typical = np.sqrt(np.mean(reported**2, axis=0))
    return spread, typical, spread / typical


def table(title: str, spread: np.ndarray, typical: np.ndarray, ratio: np.ndarray) -> None:
    print(f"\n{title}")
    print(f"  {'':>22}" + "".join(f"{n:>11}" for n in NAMES))
    print(f"  {'spread of estimates':>22}" + "".join(f"{v:>11.3g}" for v in spread))
    print(f"  {'reported 1-sigma':>22}" + "".join(f"{v:>11.3g}" for v in typical))
    print(f"  {'ratio':>22}" + "".join(f"{v:>11.2f}" for v in ratio))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--point-repeats", type=int, default=200)
    parser.add_argument("--rendered-repeats", type=int, default=50, help="fresh rendered scenes (the target)")
    parser.add_argument("--same-scene-repeats", type=int, default=20, help="one rendered scene with fresh noise (information)")
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(
        parser, "Reported 1-sigma against the spread over seeded repeats of one geometry (fresh noise each time)."
    )
    print(f"versions: {_common.versions()}")
    print(
        f"point level: 1920x1200, f=1400, distortion {REALISTIC_DISTORTION.tolist()}, 8 groups x 40 points, Gaussian"
        f" {POINT_NOISE_PX} px, geometry seed {GEOMETRY_SEED}, {arguments.point_repeats} repeats"
    )
    print(
        f"rendered: the demo's world and camera, 8 groups; {arguments.rendered_repeats} fresh scenes (texture, plan and noise"
        f" seeds 0-{arguments.rendered_repeats - 1}); {arguments.same_scene_repeats} noise seeds on one scene (plan seed {GEOMETRY_SEED})"
    )
    targets = []
    ratio_rows = []
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
        point = pool.map(point_repeat, range(arguments.point_repeats))
        point_ratio = ratios(point)
        table("point level", *point_ratio)
        ratio_rows.append(
            [f"point level, one geometry, fresh Gaussian noise ({arguments.point_repeats})", *(f"{r:.2f}" for r in point_ratio[2])]
        )
        targets += [
            (f"point level: {n} ratio {r:.2f} in [{LOW}, {HIGH}]", LOW <= r <= HIGH) for n, r in zip(NAMES, point_ratio[2], strict=True)
        ]
        if arguments.same_scene_repeats:
            rendered = pool.map(rendered_repeat, range(arguments.same_scene_repeats))
            same_scene = ratios(rendered)
            table("rendered sessions, one texture and plan, fresh sensor noise (information, not a target)", *same_scene)
            ratio_rows.append(
                [
                    f"rendered, one texture and plan, fresh sensor noise ({arguments.same_scene_repeats}; information)",
                    *(f"{r:.2f}" for r in same_scene[2]),
                ]
            )
            print(
                "  (the residuals also carry the tracking error that is fixed for a given texture and plan, so this spread,"
                " the noise alone, stays below the reported 1-sigma; what a user meets is the error against the truth of a"
                " new scene, the next table)"
            )
        if arguments.rendered_repeats:
            scenes = pool.map(rendered_scene_repeat, range(arguments.rendered_repeats))
            scene_ratio = error_ratios(scenes, DEMO_TRUTH)
            table("rendered sessions, a fresh texture and plan each (errors against the truth)", *scene_ratio)
            ratio_rows.append(
                [
                    f"rendered, a fresh texture, plan and noise each, errors against the truth ({arguments.rendered_repeats})",
                    *(f"{r:.2f}" for r in scene_ratio[2]),
                ]
            )
            targets += [
                (f"rendered, fresh scenes: {n} ratio {r:.2f} in [{LOW}, {HIGH}]", LOW <= r <= HIGH)
                for n, r in zip(NAMES, scene_ratio[2], strict=True)
            ]
    print(f"\n{time.perf_counter() - started:.0f} s on {arguments.workers} workers")
    docs.table(["repeats: spread (or RMS error) / RMS reported 1-sigma", *NAMES], ratio_rows)
    return docs.report_targets(targets)


if __name__ == "__main__":
    sys.exit(main())
