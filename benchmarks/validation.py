#!/usr/bin/env python
"""Validation by reconstruction (``rig validate``): does the rebuilt corner come out at 90
degrees, and the walls at their distances, within the 1-sigma it reports?

For each seed: a camera calibrated on the default world (8 groups, 24 frames, 1024x1024,
f = 1000, skew 0.2, 8-bit with a lab camera's photometry, ``fakes.world.REALISTIC_PHOTOMETRY``; ``lens_model = "auto"``), then
the shipped corner (``examples/worlds/corner.json``: two textured walls meeting at 90 degrees
1 m ahead, the same camera and mount; the mount's offset set to 0 here, as the plans move
about the stage's zero) seen through another 8 seeded groups and rebuilt with that
calibration (``calib.selfcal.validation.validate``, what ``rig validate`` runs). Twice: with
the stage's default stated uncertainty (0.05 degrees squareness, 0.05 % scale; it dominates
the 1-sigma) and with a measured stage (0.002 degrees, 0.002 %), where the 1-sigma is down to
the tracking and the calibration's statistical part. The simulated stage is ideal in those
two, so their errors are the tracking's alone; a third case gives the stage (of both
sessions) a squareness of 0.03 / -0.02 / 0.025 degrees and scale errors of 0.03 / -0.02 /
0.04 %, inside the stated uncertainty and not measured, which the calibration then carries
into the intrinsics and the rebuilt corner: the test of the 1-sigma.

Targets (exit code 1 when missed), on every seed and both stages: the angle between the walls
within 2 sigma of 90 degrees, and each wall's distance (the known length) within 2 sigma.

Run: python benchmarks/validation.py [--seeds 4] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import CameraModel, calibrate_sequence
from calib.selfcal.validation import validate
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import StageImperfection, World, default_world, realistic_photometry
from rig.calibration import budget_record
from rig.devices.models import StageGeometryConfig
from rig.stage_geometry import stage_geometry, stage_uncertainty

GROUPS = 8
CORNER = Path(__file__).resolve().parent.parent / "examples" / "worlds" / "corner.json"
PHOTOMETRY = realistic_photometry()  # fakes.world.REALISTIC_PHOTOMETRY: what a lab camera adds
STAGES = {
    "stated (default)": StageGeometryConfig(),
    "measured": StageGeometryConfig(squareness_sigma_deg=(0.002, 0.002, 0.002), scale_sigma_percent=(0.002, 0.002, 0.002)),
}
LIMIT_SIGMAS = 2.0
IMPERFECT = StageImperfection(squareness_deg=(0.03, -0.02, 0.025), scale_error_percent=(0.03, -0.02, 0.04))
IMPERFECT_STAGE = "stated, stage imperfect"


def true_planes(world: World) -> list[tuple[np.ndarray, float]]:
    """(normal facing the camera, distance) of each wall, from the camera at stage zero."""
    centre = np.asarray(world.mount.offset_mm, float)
    planes = []
    for plane in world.planes:
        normal = plane.axes[2]
        distance = float(normal @ (centre - np.asarray(plane.center_mm, float)))
        planes.append((normal, distance) if distance > 0 else (-normal, -distance))
    return planes


def sessions(seed: int, stage: StageImperfection) -> tuple:
    """(the wall's calibration, the corner's frames, the corner's true walls)."""
    wall = default_world(seed)
    wall.photometry, wall.stage = PHOTOMETRY, stage
    wall_frames = render_sequence(wall, random_translation_groups(GROUPS, seed=np.random.default_rng(seed)))
    calibration = calibrate_sequence(wall_frames, with_distortion="auto")
    corner = World.load(CORNER)
    corner.seed, corner.photometry, corner.stage = 1000 + seed, PHOTOMETRY, stage
    corner.mount = corner.mount.model_copy(update={"offset_mm": (0.0, 0.0, 0.0)})
    frames = render_sequence(corner, random_translation_groups(GROUPS, seed=np.random.default_rng(1000 + seed)))
    return calibration, frames, true_planes(corner)


def one_run(seed: int) -> list[dict]:
    ideal = sessions(seed, StageImperfection())
    imperfect = sessions(seed, IMPERFECT)
    cases = [(name, geometry, ideal) for name, geometry in STAGES.items()] + [(IMPERFECT_STAGE, StageGeometryConfig(), imperfect)]
    runs = []
    for stage, geometry, (calibration, frames, truth) in cases:
        budget = budget_record(calibration, geometry)
        refined = calibration.refined
        names = tuple(budget.statistical)
        camera = CameraModel(refined.K, refined.distortion, calibration.image_size, np.asarray(budget.total_covariance), names)
        rebuilt = validate(frames, camera, refined.stage_to_camera, stage_geometry(geometry), stage_uncertainty(geometry).geometry_sigma())
        run: dict = {"seed": seed, "stage": stage, "planes": len(rebuilt.planes), "lens": int(calibration.with_distortion)}
        matched = {}
        for index, plane in enumerate(rebuilt.planes):
            for normal, distance in truth:
                if normal @ plane.normal > np.cos(np.radians(5.0)):
                    matched[index] = (normal, distance)
        if len(matched) != 2 or (0, 1) not in rebuilt.angles_deg:
            run["failure"] = f"{len(rebuilt.planes)} planes found, {len(matched)} matched to the walls"
            runs.append(run)
            continue
        angle = rebuilt.angles_deg[(0, 1)]
        expected_angle = float(np.degrees(np.arccos(np.clip(matched[0][0] @ matched[1][0], -1, 1))))
        run.update(
            angle=angle.value,
            angle_error=angle.value - expected_angle,
            angle_sigma=angle.std_total,
            angle_statistical=angle.std_statistical,
            angle_z=(angle.value - expected_angle) / angle.std_total,
            distance_errors=[rebuilt.planes[i].distance_mm.value - matched[i][1] for i in (0, 1)],
            distance_sigmas=[rebuilt.planes[i].distance_mm.std_total for i in (0, 1)],
            distance_z=[(rebuilt.planes[i].distance_mm.value - matched[i][1]) / rebuilt.planes[i].distance_mm.std_total for i in (0, 1)],
            rms_mm=[p.rms_mm for p in rebuilt.planes],
            pairs=rebuilt.pairs,
        )
        runs.append(run)
    return runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(
        parser, "Validation by reconstruction: the corner's angle and the walls' distances against their 1-sigma."
    )
    print(f"versions: {_common.versions()}")
    print(f"calibrated on the default world, validated on {CORNER.name}: {GROUPS} groups each, 1024x1024, f = 1000, skew 0.2")
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
        runs = [run for seed_runs in pool.map(one_run, range(arguments.seeds)) for run in seed_runs]
    header = [
        "seed",
        "stage",
        "angle deg",
        "error deg",
        "1-sigma deg",
        "statistical deg",
        "z",
        "distance errors mm",
        "1-sigma mm",
        "z",
        "RMS mm",
    ]
    rows = []
    angles_ok = distances_ok = True
    for run in runs:
        if "failure" in run:
            angles_ok = distances_ok = False
            rows.append([str(run["seed"]), run["stage"], run["failure"], *["-"] * 8])
            continue
        angles_ok &= abs(run["angle_z"]) <= LIMIT_SIGMAS
        distances_ok &= all(abs(z) <= LIMIT_SIGMAS for z in run["distance_z"])
        rows.append(
            [
                str(run["seed"]),
                run["stage"],
                f"{run['angle']:.4f}",
                f"{run['angle_error']:+.4f}",
                f"{run['angle_sigma']:.4f}",
                f"{run['angle_statistical']:.4f}",
                f"{run['angle_z']:+.2f}",
                " ".join(f"{e:+.3f}" for e in run["distance_errors"]),
                " ".join(f"{s:.3f}" for s in run["distance_sigmas"]),
                " ".join(f"{z:+.2f}" for z in run["distance_z"]),
                " ".join(f"{r:.3f}" for r in run["rms_mm"]),
            ]
        )
    print()
    print(" | ".join(header))
    for row in rows:
        print(" | ".join(row))
    docs.table(header, rows)
    print(f"\n{len(runs)} runs in {time.perf_counter() - started:.0f} s")
    return docs.report_targets(
        [
            (f"the angle between the walls within {LIMIT_SIGMAS:g} sigma of 90 degrees on every run", angles_ok),
            (f"each wall's distance within {LIMIT_SIGMAS:g} sigma on every run", distances_ok),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
