#!/usr/bin/env python
"""What an imperfect stage does to the calibration, and whether the error budget covers it.

Point level: the paper's camera (1024x1024, f = 1000, skew 0.2, principal point at the
centre), 8 groups of 2 orthogonal moves (100-300 mm), 40 points per group, Gaussian pixel
noise 0.1 px. The observations are made by an imperfect stage (``fakes.stage_errors``) while
the refinement is told the commanded moves.

1. One stage error at a time (the table of issue 11), median over 8 seeds: the signed error
   of each intrinsic, beside the budget's systematic 1-sigma under the default stated
   uncertainty ([stage.geometry]'s defaults: 0.05 degrees, 0.05%, 0.01 mm, 0.001 degrees).
2. Coverage: over 40 seeds, a stage drawn from the stated uncertainty (squareness, scale,
   repeatability and error motion all injected), the refinement told the ideal stage:
   |error| / total 1-sigma must be below 2 for at least 90% of the (seed, parameter) pairs.
3. The noise floor: the same stages' geometry errors alone, with the refinement told the
   injected axis map: |error| / statistical 1-sigma below 2 for at least 90% of the pairs.

Run: python benchmarks/stage_errors.py [--seeds 40] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import PARAMETER_NAMES, camera_matrix
from calib.selfcal.budget import StageUncertainty, error_budget
from calib.selfcal.refine import Observations, refine
from calib.selfcal.stage_geometry import StageGeometry
from fakes.point_scene import simulate_motion_set
from fakes.stage_errors import StageErrors, observe
from rig.devices.models import StageGeometryConfig
from rig.stage_geometry import stage_uncertainty

K = camera_matrix(1000.0, 1000.0, 0.2, 511.5, 511.5)
TRUTH = np.array([1000.0, 1000.0, 0.2, 511.5, 511.5])
NOISE_PX = 0.1
GROUPS = 8
POINTS = 40
STATED: StageUncertainty = stage_uncertainty(StageGeometryConfig())
CASES: list[tuple[str, StageGeometry]] = [
    ("none", StageGeometry()),
    ("X-Y squareness 0.1 degrees", StageGeometry(squareness_rad=(np.radians(0.1), 0.0, 0.0))),
    ("X-Z squareness 0.1 degrees", StageGeometry(squareness_rad=(0.0, np.radians(0.1), 0.0))),
    ("Y scale +0.1%", StageGeometry(scale_error=(0.0, 0.001, 0.0))),
    ("Z scale +0.5%", StageGeometry(scale_error=(0.0, 0.0, 0.005))),
]
LIMIT_SIGMAS = 2.0
COVERED_FRACTION = 0.9


def _scene(seed: int):
    return simulate_motion_set(K, (0, 0, 1023, 1023), GROUPS, seed=seed, points_per_group=POINTS)


def _told(groups: list[Observations], geometry: StageGeometry) -> list[Observations]:
    return [Observations(g.base_points, g.moved_points, geometry.true_displacements(g.moves_mm)) for g in groups]


def one_error(job: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(error, statistical 1-sigma, systematic 1-sigma) of one case and seed."""
    case, seed = job
    scene = _scene(seed)
    groups = observe(scene, StageErrors(geometry=CASES[case][1]), NOISE_PX, np.random.default_rng(100 + seed))
    solution = refine(groups, seed=K)
    budget = error_budget(groups, solution, False, STATED)
    return solution.parameters() - TRUTH, budget.statistical, budget.systematic


def drawn_stage(seed: int) -> StageErrors:
    rng = np.random.default_rng(5000 + seed)
    squareness = rng.normal(0.0, STATED.squareness_rad)
    scale = rng.normal(0.0, STATED.scale_error)
    geometry = StageGeometry(squareness_rad=tuple(squareness), scale_error=tuple(scale))
    return StageErrors(geometry=geometry, repeatability_mm=STATED.repeatability_mm, rotation_rad=STATED.rotation_rad)


def coverage_trial(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(error told the ideal stage, its statistical and total 1-sigma, and the error / statistical
    1-sigma when told the injected axis map of a stage with geometry errors only)."""
    scene = _scene(seed)
    stage = drawn_stage(seed)
    groups = observe(scene, stage, NOISE_PX, np.random.default_rng(7000 + seed))
    solution = refine(groups, seed=K)
    budget = error_budget(groups, solution, False, STATED)
    geometry_only = observe(scene, StageErrors(geometry=stage.geometry), NOISE_PX, np.random.default_rng(9000 + seed))
    informed = refine(_told(geometry_only, stage.geometry), seed=K)
    informed_sigma = np.array([informed.std[n] for n in PARAMETER_NAMES])
    return solution.parameters() - TRUTH, budget.statistical, budget.total, (informed.parameters() - TRUTH) / informed_sigma


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=40, help="stages drawn for the coverage check (at least 30)")
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(parser, "An imperfect stage the calibration is not told of, and the error budget beside it.")
    print(f"versions: {_common.versions()}")
    print(f"point level: 1024x1024, f=1000, skew 0.2, {GROUPS} groups x {POINTS} points, Gaussian {NOISE_PX} px")
    print(
        f"stated uncertainty (the [stage.geometry] defaults): squareness {np.degrees(STATED.squareness_rad[0]):.3f} deg,"
        f" scale {100 * STATED.scale_error[0]:.3f}%, repeatability {STATED.repeatability_mm} mm,"
        f" rotation {np.degrees(STATED.rotation_rad):.4f} deg"
    )
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
        singles = pool.map(one_error, [(case, seed) for case in range(len(CASES)) for seed in range(8)])
        trials = pool.map(coverage_trial, range(arguments.seeds))
    print("\n1. one stage error at a time, told the ideal stage: median signed error (px) over 8 seeds")
    print(
        f"  {'stage error':<28}"
        + "".join(f"{n:>9}" for n in PARAMETER_NAMES)
        + "   statistical fu   budget's stage 1-sigma (fu fv skew u0 v0)"
    )
    single_rows = []
    for case, (label, _) in enumerate(CASES):
        rows = singles[8 * case : 8 * case + 8]
        error = np.median([r[0] for r in rows], axis=0)
        statistical = np.median([r[1][0] for r in rows])
        systematic = np.median([r[2][:5] for r in rows], axis=0)
        single_rows.append([label, *(f"{v:+.3f}" for v in error)])
        if case == 0:
            stated_systematic, stated_statistical = systematic, statistical
        print(
            f"  {label:<28}"
            + "".join(f"{v:>+9.3f}" for v in error)
            + f"   {statistical:>14.4f}   "
            + " ".join(f"{v:.3f}" for v in systematic)
        )
    single_rows.append(["budget's systematic 1-sigma (default stated uncertainty)", *(f"{v:.3f}" for v in stated_systematic)])
    single_rows.append(["statistical 1-sigma", f"{stated_statistical:.3f}", "", "", "", ""])
    docs.table(["stage error the calibration is not told of: median signed error, px", *PARAMETER_NAMES], single_rows)
    errors = np.array([t[0] for t in trials])
    statistical = np.array([t[1][:5] for t in trials])
    total = np.array([t[2][:5] for t in trials])
    informed = np.array([t[3] for t in trials])
    covered = np.mean(np.abs(errors) / total < LIMIT_SIGMAS)
    naive = np.mean(np.abs(errors) / statistical < LIMIT_SIGMAS)
    floor = np.mean(np.abs(informed) < LIMIT_SIGMAS)
    print(f"\n2. {arguments.seeds} stages drawn from the stated uncertainty, told the ideal stage")
    print(f"  {'':<34}" + "".join(f"{n:>9}" for n in PARAMETER_NAMES))
    print(f"  {'RMS error (px)':<34}" + "".join(f"{v:>9.3f}" for v in np.sqrt(np.mean(errors**2, axis=0))))
    print(f"  {'RMS total 1-sigma (px)':<34}" + "".join(f"{v:>9.3f}" for v in np.sqrt(np.mean(total**2, axis=0))))
    print(f"  {'RMS statistical 1-sigma (px)':<34}" + "".join(f"{v:>9.4f}" for v in np.sqrt(np.mean(statistical**2, axis=0))))
    print(
        f"  {'share |error| < 2 total sigma':<34}" + "".join(f"{v:>9.2f}" for v in np.mean(np.abs(errors) / total < LIMIT_SIGMAS, axis=0))
    )
    print(f"  all parameters: {100 * covered:.0f}% within 2 total sigma; {100 * naive:.0f}% within 2 statistical sigma alone")
    print("\n3. the same stages' geometry errors alone, told the injected axis map")
    print(f"  {'RMS error / statistical 1-sigma':<34}" + "".join(f"{v:>9.2f}" for v in np.sqrt(np.mean(informed**2, axis=0))))
    print(f"  all parameters: {100 * floor:.0f}% within 2 statistical sigma")
    print(f"\n{time.perf_counter() - started:.0f} s on {arguments.workers} workers")
    docs.table(
        [f"{arguments.seeds} stages drawn from the stated uncertainty", *PARAMETER_NAMES],
        [
            ["RMS error told the ideal stage (px)", *(f"{v:.3f}" for v in np.sqrt(np.mean(errors**2, axis=0)))],
            ["RMS total 1-sigma (px)", *(f"{v:.3f}" for v in np.sqrt(np.mean(total**2, axis=0)))],
            ["told the injected axis map: RMS error / statistical 1-sigma", *(f"{v:.2f}" for v in np.sqrt(np.mean(informed**2, axis=0)))],
        ],
    )
    return docs.report_targets(
        [
            (f"at least {arguments.seeds} >= 30 seeds", arguments.seeds >= 30),
            (
                f"|error| < 2 total sigma for {100 * covered:.0f}% >= 90% of the parameters"
                f" ({100 * naive:.0f}% within 2 statistical sigma alone)",
                covered >= COVERED_FRACTION,
            ),
            (f"told the injected geometry, |error| < 2 statistical sigma for {100 * floor:.0f}% >= 90%", floor >= COVERED_FRACTION),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
