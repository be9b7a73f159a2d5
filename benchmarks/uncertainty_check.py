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

For information, each fresh scene's errors are recomputed from its true tracking errors (the
observed moved pixels less where the world puts the base pixels' scene points), to first
order, (J^T J)^-1 J^T e: as tracked (target: they account for the errors, correlation 0.99 or
more), and with the same errors exchanged at random between the tracks of a moved frame within
128 px and 512 px cells and within the whole frame. The white-noise 1-sigma assumes the errors'
arrangement over the image does not matter; these rows show where it does.

Run: python benchmarks/uncertainty_check.py [--point-repeats 200] [--rendered-repeats 50] [--same-scene-repeats 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np
import scipy.sparse.linalg

from calib import camera_matrix
from calib.camera import ideal_coordinates, project
from calib.selfcal import refine as refine_module
from calib.selfcal.refine import Observations, refine
from calib.selfcal.sequence import CapturedFrame, SequenceCalibration, calibrate_sequence
from fakes.point_scene import simulate_motion_set
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import Photometry, World, default_world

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


def _rendered(seed: int, fresh_scene: bool) -> tuple[World, list[CapturedFrame], SequenceCalibration]:
    world = default_world(seed if fresh_scene else 0)
    world.photometry = Photometry(bit_depth=8, read_noise=0.01, shot_noise=True, full_well_e=20000.0)
    world.seed = 500 + seed
    frames = render_sequence(world, random_translation_groups(8, seed=seed if fresh_scene else GEOMETRY_SEED))
    return world, frames, calibrate_sequence(frames, with_distortion=True)


def rendered_repeat(seed: int, fresh_scene: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """One rendered calibration: the same texture and plan with fresh sensor noise, or with
    ``fresh_scene`` a new texture, plan and noise (what a user's next session is)."""
    _, _, result = _rendered(seed, fresh_scene)
    estimate = np.concatenate([result.refined.parameters(), result.refined.distortion])
    return estimate, np.array([result.refined.std[n] for n in NAMES])


# How the fresh scenes' tracking errors are rearranged before their influence is computed:
# kept where they are, then exchanged at random between the tracks of one moved frame within
# square cells of these sides (px; None: the whole frame).
ARRANGEMENTS: tuple[tuple[str, int | None], ...] = (
    ("as tracked", 0),
    ("exchanged within 128 px cells", 128),
    ("exchanged within 512 px cells", 512),
    ("exchanged within each frame", None),
)


def true_moved_pixels(world: World, base_px: np.ndarray, base_mm: np.ndarray, moved_mm: np.ndarray) -> np.ndarray:
    """Where the scene point behind each base pixel truly is in the moved frame (the demo's
    world: one plane)."""
    camera_model = world.camera
    lens = camera_model.distortion if camera_model.has_distortion else None
    rays_base = np.column_stack([ideal_coordinates(base_px, camera_model.K, lens), np.ones(len(base_px))])
    rotation, centre = world.camera_pose(base_mm)
    directions = rays_base @ rotation  # camera rays in world axes
    plane = world.planes[0]
    normal, origin = plane.axes[2], np.asarray(plane.center_mm, float)
    points = centre + ((origin - centre) @ normal / (directions @ normal))[:, None] * directions
    moved_rotation, moved_centre = world.camera_pose(moved_mm)
    return project(camera_model.K, (points - moved_centre) @ moved_rotation.T, lens)


def rendered_scene_repeat(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fresh scene's estimate and 1-sigma, and the parameter errors its true tracking errors
    cause to first order, (J^T J)^-1 J^T e, arranged as tracked and rearranged (ARRANGEMENTS):
    where a residual's structure, not its size, decides how far the estimates move."""
    world, frames, result = _rendered(seed, fresh_scene=True)
    refined = result.refined
    layout = refine_module._Layout(result.observations, True)
    stage_mm = {frame.name: frame.stage_position_mm for frame in frames}
    errors = np.zeros((len(layout.point), 2))  # observed - true; a base pixel defines its point
    for group, names in enumerate(result.frame_names):
        base_points = result.observations[group].base_points
        for index, name in enumerate(names[1:], start=1):
            chosen = (layout.group == group) & (layout.frame == index)
            truth = true_moved_pixels(world, base_points, stage_mm[names[0]], stage_mm[name])
            errors[chosen] = layout.pixels[chosen] - truth[layout.point[chosen] - layout.point_offsets[group]]
    jacobian = refine_module._jacobian(refined.unknowns, layout).tocsc()
    solve = scipy.sparse.linalg.factorized((jacobian.T @ jacobian).tocsc())
    rng = np.random.default_rng(seed)
    influences = []
    for _, cell_px in ARRANGEMENTS:
        arranged = errors.copy()
        if cell_px != 0:
            where = np.floor(layout.pixels / (cell_px or np.inf))  # a cell's column and row (0 for the whole frame)
            _, cells = np.unique(np.column_stack([layout.group, layout.frame, where]), axis=0, return_inverse=True)
            for cell in np.unique(cells[layout.frame > 0]):
                members = np.flatnonzero(cells == cell)
                arranged[members] = errors[rng.permutation(members)]
        influences.append(solve(jacobian.T @ arranged.ravel())[: len(NAMES)])
    estimate = np.concatenate([refined.parameters(), refined.distortion])
    return estimate, np.array([refined.std[n] for n in NAMES]), np.array(influences)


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
            decomposed = pool.map(rendered_scene_repeat, range(arguments.rendered_repeats))
            scenes = [(estimate, sigma) for estimate, sigma, _ in decomposed]
            scene_ratio = error_ratios(scenes, DEMO_TRUTH)
            table("rendered sessions, a fresh texture and plan each (errors against the truth)", *scene_ratio)
            sigmas = np.array([sigma for _, sigma, _ in decomposed])
            influences = np.array([influence for _, _, influence in decomposed])  # (scenes, arrangements, parameters)
            actual = np.array([estimate for estimate, _ in scenes]) - DEMO_TRUTH
            explained = min(np.corrcoef(actual[:, k], influences[:, 0, k])[0, 1] for k in range(len(NAMES)))
            print("\n  RMS of (the error the true tracking errors cause, to first order) / reported 1-sigma (information):")
            print(f"  {'':>30}" + "".join(f"{n:>8}" for n in NAMES))
            decomposition_rows = []
            for index, (label, _) in enumerate(ARRANGEMENTS):
                ratio_of = np.sqrt(np.mean((influences[:, index] / sigmas) ** 2, axis=0))
                print(f"  {label:>30}" + "".join(f"{r:>8.2f}" for r in ratio_of))
                decomposition_rows.append(
                    [
                        f"the same scenes: the errors their true tracking errors cause, {label} (information)",
                        *(f"{r:.2f}" for r in ratio_of),
                    ]
                )
            print(
                f"  (as tracked, they account for the errors: correlation at least {explained:.3f} over the parameters. The"
                " other rows exchange the same errors at random between nearby tracks of a moved frame: where they near 1"
                " and 'as tracked' does not, it is the errors' arrangement over the image, not their size, that the"
                " white-noise 1-sigma misjudges)"
            )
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
            targets.append(
                (f"the true tracking errors account for the fresh scenes' errors (correlation {explained:.3f} >= 0.99)", explained >= 0.99)
            )
            ratio_rows += decomposition_rows
    print(f"\n{time.perf_counter() - started:.0f} s on {arguments.workers} workers")
    docs.table(["repeats: spread (or RMS error) / RMS reported 1-sigma", *NAMES], ratio_rows)
    return docs.report_targets(targets)


if __name__ == "__main__":
    sys.exit(main())
