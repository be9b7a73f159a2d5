#!/usr/bin/env python
"""Lens models chosen by the data: does ``lens_model = "auto"`` pick the lens's own family?

The default world (seeded), 8 groups (24 frames) rendered at 1024x1024, f = 1000, skew 0.2,
8-bit with a lab camera's photometry (fakes.world.REALISTIC_PHOTOMETRY: vignetting, defocus
that follows depth, dust, shot and read noise), through four lenses of OpenCV's model:

- narrow: k1 -0.05, k2 0.01 (the four coefficients hold it);
- wide: k1 -0.28, k2 0.09, p1 0.0003, p2 0.0002, k3 -0.015 (needs k3);
- rational: (1 + k1 r^2) / (1 + k4 r^2), k1 2.0, k4 2.3, p1 0.0003, p2 0.0002 (OpenCV's 8 with
  k2 k3 k5 k6 zero: 7 % of barrel distortion in the corners, as rational fits of lab lenses give;
  the best k1 k2 k3 leave 0.7 px of it, fu 40 sigma off). The earlier rational lens here, the
  wide one over 1 + 0.1 r^2, is held by k1 k2 k3 within 0.004 px: no data can ask for k4 there;
- fisheye: 150 degrees on the diagonal, Kannala-Brandt k1 0.02, k2 -0.005, k3 0.001, k4 0, f = 540
  (its own family has no smaller model; OpenCV's largest cannot start on it: no "one smaller").

For each lens and seed the sequence is calibrated with ``with_distortion="auto"`` (what
``[calibration] lens_model = "auto"`` runs), then with the model one smaller than the lens's
own (the adequacy check must warn) and with the lens's own (it must stay silent). Targets:
auto picks the generating family in at least 95 % of the runs and never a larger one on the
narrow lens; fu and fv within 0.02 % of the truth (the fisheye 0.05 %) and |error| / statistical
1-sigma <= 3 for every intrinsic; the adequacy check warns one model too small and is silent on
the right one.

Run: python benchmarks/lens_models.py [--seeds 6] [--workers 2]; to look into one lens:
[--lenses wide] [--first-seed 6] [--photometry ideal|vignetting|no-vignetting] (the lab
camera's photometry without any of it, with its vignetting alone, with all of it but that).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import PARAMETER_NAMES, CalibrationError, calibrate_sequence
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import Photometry, WorldCamera, default_world, realistic_photometry

GROUPS = 8
PHOTOMETRY = realistic_photometry()  # fakes.world.REALISTIC_PHOTOMETRY: what a lab camera adds
PHOTOMETRIES = {
    "realistic": PHOTOMETRY,
    "ideal": Photometry(),
    "vignetting": Photometry(vignetting=PHOTOMETRY.vignetting, roll_off=PHOTOMETRY.roll_off),
    "no-vignetting": realistic_photometry(vignetting=0.0, roll_off=0.0),
}
WIDE = (-0.28, 0.09, 0.0003, 0.0002, -0.015)
LENSES = {
    "narrow": ((-0.05, 0.01, 0.0, 0.0), 4),
    "wide": (WIDE, 5),
    "rational": ((2.0, 0.0, 0.0003, 0.0002, 0.0, 2.3, 0.0, 0.0), 6),
    "fisheye": ((0.02, -0.005, 0.001, 0.0), "fisheye"),
}
SMALLER = {5: 4, 6: 5}
MODELS = (4, 5, 6, "prism", "fisheye")  # what auto estimates; 6 is opencv8 with k5 k6 held at zero
FAMILY = {4: "opencv4", 5: "opencv5", 6: "opencv8", "prism": "opencv12", "fisheye": "fisheye"}
LIMIT_PERCENT = {"fisheye": 0.05}  # and 0.02 for the others
LIMIT_Z = 3.0
FISHEYE_FOCAL_PX = 540.0  # 150 degrees on the 1024x1024 diagonal with these k1..k4


def camera(distortion: tuple[float, ...], lens_model: str = "opencv") -> WorldCamera:
    focal = FISHEYE_FOCAL_PX if lens_model == "fisheye" else 1000.0
    return WorldCamera(
        width_px=1024, height_px=1024, fu=focal, fv=focal, skew=0.2, u0=511.5, v0=511.5, distortion=distortion, lens_model=lens_model
    )


def adequacy_warns(frames: list, terms: int | str) -> bool | None:
    """Whether the adequacy check warns with the lens model held at ``terms``; None when the
    calibration with it fails (a strong lens's rational terms from the start can)."""
    try:
        return not calibrate_sequence(frames, with_distortion=terms).lens_adequacy.adequate
    except CalibrationError:
        return None


def one_run(task: tuple[str, int, str]) -> dict:
    lens, seed, photometry = task
    distortion, own = LENSES[lens]
    world = default_world(seed)
    world.camera, world.photometry = camera(distortion, "fisheye" if own == "fisheye" else "opencv"), PHOTOMETRIES[photometry]
    frames = render_sequence(world, random_translation_groups(GROUPS, seed=np.random.default_rng(seed)))
    run: dict = {"lens": lens, "seed": seed, "chosen": None, "failure": None, "own_warns": None, "smaller_warns": None}
    try:
        chosen = calibrate_sequence(frames, with_distortion="auto")
    except CalibrationError as error:
        run["failure"] = str(error).split(" (")[0]
        return run
    truth = np.array([getattr(world.camera, n) for n in PARAMETER_NAMES])
    refined = chosen.refined
    error = refined.parameters() - truth
    sigma = np.array([refined.std[n] for n in PARAMETER_NAMES])
    # The thin prism is chosen as the coefficients' indices: any of them is the 12-coefficient model.
    picked = "prism" if isinstance(chosen.with_distortion, tuple) else chosen.with_distortion
    run.update(chosen=picked, percent=100 * error[:2] / truth[:2], z=error / sigma, rms=refined.rms_px)
    run["own_warns"] = not chosen.lens_adequacy.adequate if run["chosen"] == own else adequacy_warns(frames, own)
    if own in SMALLER:
        run["smaller_warns"] = adequacy_warns(frames, SMALLER[own])
    return run


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--lenses", nargs="+", choices=list(LENSES), default=list(LENSES))
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--photometry", choices=list(PHOTOMETRIES), default="realistic")
    arguments, docs = _common.start(parser, "Lens models chosen by the data: the family auto picks, and the error beside it.")
    print(f"versions: {_common.versions()}")
    print(
        f"the default world, {GROUPS} groups, 1024x1024, f = 1000 (the fisheye {FISHEYE_FOCAL_PX:.0f}), skew 0.2, 8-bit,"
        f" photometry {arguments.photometry}" + (" (fakes.world.REALISTIC_PHOTOMETRY)" if arguments.photometry == "realistic" else "")
    )
    started = time.perf_counter()
    seeds = range(arguments.first_seed, arguments.first_seed + arguments.seeds)
    tasks = [(lens, seed, arguments.photometry) for lens in arguments.lenses for seed in seeds]
    with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
        runs = pool.map(one_run, tasks)
    header = [
        "lens",
        "runs",
        "auto picked (opencv4 / 5 / 8 / 12 / fisheye / failed)",
        "own family",
        "max fu, fv error (%)",
        "max z (sigma)",
        "RMS px",
        "warns one smaller",
        "silent on own",
    ]
    rows = []
    picked_own = larger_on_narrow = 0
    accurate = covered = warned = silent = True
    for lens in arguments.lenses:
        own = LENSES[lens][1]
        mine = [r for r in runs if r["lens"] == lens]
        done = [r for r in mine if r["chosen"] is not None]
        counts = [sum(r["chosen"] == n for r in mine) for n in MODELS] + [len(mine) - len(done)]
        own_share = counts[MODELS.index(own)] / len(mine)
        picked_own += counts[MODELS.index(own)]
        if lens == "narrow":
            larger_on_narrow = counts[1] + counts[2] + counts[3]
        worst_percent = max((float(np.max(np.abs(r["percent"]))) for r in done), default=float("nan"))
        worst_z = max((float(np.max(np.abs(r["z"]))) for r in done), default=float("nan"))
        accurate &= bool(worst_percent <= LIMIT_PERCENT.get(lens, 0.02)) and len(done) == len(mine)
        covered &= bool(worst_z <= LIMIT_Z) and len(done) == len(mine)
        smaller = [r["smaller_warns"] for r in done] if own in SMALLER else []
        warned &= all(w is True for w in smaller)
        silent &= all(r["own_warns"] is False for r in done) and len(done) == len(mine)
        rows.append(
            [
                lens,
                str(len(mine)),
                " / ".join(map(str, counts)),
                f"{100 * own_share:.0f} %",
                f"{worst_percent:.4f}",
                f"{worst_z:.1f}",
                f"{np.median([r['rms'] for r in done]):.3f}" if done else "-",
                f"{sum(w is True for w in smaller)} of {len(smaller)}"
                + (f" ({sum(w is None for w in smaller)} failed)" if None in smaller else "")
                if smaller
                else "-",
                f"{sum(r['own_warns'] is False for r in done)} of {len(mine)}",
            ]
        )
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("\n" + "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))
    for run in runs:
        if run["chosen"] is None:
            print(f"  {run['lens']:<9} seed {run['seed']}: auto failed: {run['failure']}")
            continue
        print(
            f"  {run['lens']:<9} seed {run['seed']}: auto {FAMILY[run['chosen']]}, fu fv {run['percent'][0]:+.4f} {run['percent'][1]:+.4f} %,"
            " z " + " ".join(f"{v:+.1f}" for v in run["z"]) + f", RMS {run['rms']:.3f} px,"
            f" warns on its own model {run['own_warns']}, one smaller {run['smaller_warns']}"
        )
    for lens in arguments.lenses:
        z = np.array([r["z"] for r in runs if r["lens"] == lens and r["chosen"] is not None])
        if len(z):
            print(
                f"  {lens:<9} z over {len(z)} runs, {' '.join(PARAMETER_NAMES)}: RMS "
                + " ".join(f"{v:.2f}" for v in np.sqrt(np.mean(z**2, axis=0)))
                + ", mean "
                + " ".join(f"{v:+.2f}" for v in z.mean(axis=0))
            )
    print(f"{time.perf_counter() - started:.0f} s on {arguments.workers} workers")
    docs.table(header, rows)
    total = len(runs)
    return docs.report_targets(
        [
            (f"auto picks the generating family in {100 * picked_own / total:.0f} % >= 95 % of the runs", picked_own >= 0.95 * total),
            (f"never a larger model on the narrow lens ({larger_on_narrow} runs)", larger_on_narrow == 0),
            ("fu and fv within 0.02 % of the truth (the fisheye 0.05 %)", accurate),
            (f"every intrinsic within {LIMIT_Z:.0f} statistical sigma", covered),
            ("the adequacy check warns on the model one smaller than the lens", warned),
            ("the adequacy check is silent on the lens's own model", silent),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
