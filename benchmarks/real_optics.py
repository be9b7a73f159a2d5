#!/usr/bin/env python
"""Real cameras and real lenses: the self-calibration under what real optics and sensors add.

The default world (seeded), 8 groups (24 frames) rendered at 1024x1024, f = 1000, skew 0.2,
lens k1 -0.05 unless said, calibrated with ``lens_model = "auto"``, each effect alone and all
together, at realistic strength (``fakes.world.Photometry``):

- defocus that follows depth: focused at 2 m, blur circles 0.3-2 px across the wall's depths;
- sensor: shot noise (full well 20000 e-) and read noise (1 %), hot pixels (1e-4 of them), a
  10-bit sensor delivered as MJPEG at quality 85;
- dust: 15 soft dark blobs fixed to the sensor (3-15 px, up to 30 % darker);
- flicker: exposure changing by 3.5 % (1-sigma) from frame to frame, and one group's base frame
  under a lamp (+25 %);
- vignetting: cos^4 at half strength and a mechanical roll-off of 25 % (47 % darker in the
  corners), alone and with the dust;
- a wide-angle lens with an r^6 term (k1 -0.28, k2 0.09, k3 -0.015), no other effect;
- all of the photometric effects together, and the same without the field fixed to the sensor
  or the frame (vignetting, dust, flicker, lamp), the reference for its RMS.

Targets (exit code 1 when missed), per effect over the seeds: median |error| / statistical
1-sigma of the five intrinsics <= 1 (the issue's "within 2x of its statistical 1-sigma"); fu
and fv within 0.01 % of the truth on every run; the residual RMS within 1.5x of the same
sessions rendered without the photometric field (for an effect that has none, itself).

Run: python benchmarks/real_optics.py [--seeds 6] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from calib import PARAMETER_NAMES, CalibrationError, calibrate_sequence
from calib.selfcal.sequence import CapturedFrame
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import REALISTIC_PHOTOMETRY, Photometry, World, WorldCamera, default_world

GROUPS = 8
NARROW = (-0.05, 0.0, 0.0, 0.0, 0.0)
WIDE = (-0.28, 0.09, 0.0003, 0.0002, -0.015)


def _realistic(*names: str) -> dict:
    return {name: REALISTIC_PHOTOMETRY[name] for name in names}


SENSOR = _realistic("read_noise", "shot_noise", "full_well_e")
DEFOCUS = _realistic("focus_mm", "blur_px_per_dioptre")
NOISE = {"hot_pixels": 1e-4, "bit_depth": 10, "jpeg_quality": 85}
DUST = _realistic("dust_spots", "dust_depth")
FLICKER = {"flicker": 0.035}
VIGNETTING = _realistic("vignetting", "roll_off")
LAMP_EXPOSURE = 1.25  # of the exposure
EXPOSURE = float(REALISTIC_PHOTOMETRY["exposure"])  # headroom, as a user sets it: the brightest texture saturates under flicker
# effect: (photometry beyond the sensor's, lens, lamp on one base frame, the reference effect
# for the RMS: the same sessions without the photometric field)
EFFECTS: dict[str, tuple[dict, tuple[float, ...], bool, str]] = {
    "none": ({}, NARROW, False, "none"),
    "defocus following depth": (DEFOCUS, NARROW, False, "defocus following depth"),
    "hot pixels, 10-bit, MJPEG 85": (NOISE, NARROW, False, "hot pixels, 10-bit, MJPEG 85"),
    "dust": (DUST, NARROW, False, "none"),
    "flicker and a lamp": (FLICKER, NARROW, True, "none"),
    "vignetting": (VIGNETTING, NARROW, False, "none"),
    "vignetting and dust": ({**VIGNETTING, **DUST}, NARROW, False, "none"),
    "wide-angle lens (r^6)": ({}, WIDE, False, "wide-angle lens (r^6)"),
    "all photometric effects": ({**DEFOCUS, **NOISE, **DUST, **FLICKER, **VIGNETTING}, NARROW, True, "all without the field"),
    "all without the field": ({**DEFOCUS, **NOISE}, NARROW, False, "all without the field"),
}
LIMIT_PERCENT = 0.01
LIMIT_MEDIAN_Z = 1.0
LIMIT_RMS_RATIO = 1.5


def render(world: World, seed: int, lamp: bool) -> list[CapturedFrame]:
    """The seed's groups rendered by the fake camera; with ``lamp`` the second group's base
    frame under a lamp."""

    def exposure(group: int, step: int) -> float:
        return EXPOSURE * (LAMP_EXPOSURE if lamp and group == 2 and step == 0 else 1.0)

    return render_sequence(world, random_translation_groups(GROUPS, seed=np.random.default_rng(seed)), exposure=exposure)


def one_run(task: tuple[str, int]) -> dict:
    effect, seed = task
    photometry, lens, lamp, _ = EFFECTS[effect]
    world = default_world(seed)
    world.camera = WorldCamera(width_px=1024, height_px=1024, fu=1000.0, fv=1000.0, skew=0.2, u0=511.5, v0=511.5, distortion=lens)
    world.photometry = Photometry(**SENSOR, exposure=EXPOSURE, **photometry)
    run: dict = {"effect": effect, "seed": seed}
    try:
        result = calibrate_sequence(render(world, seed, lamp), with_distortion="auto")
    except CalibrationError as error:
        run["failure"] = str(error).split(" (")[0]
        return run
    truth = np.array([getattr(world.camera, n) for n in PARAMETER_NAMES])
    error = result.refined.parameters() - truth
    sigma = np.array([result.refined.std[n] for n in PARAMETER_NAMES])
    run.update(
        error=error,
        percent=100 * error[:2] / truth[:2],
        z=error / sigma,
        rms=result.refined.rms_px,
        lens=int(result.with_distortion),
        rejected=result.frames_rejected,
        groups=len(result.groups_used),
        vignetting=result.sensor_field.darkest_share if result.sensor_field is not None else float("nan"),
        divided=bool(result.sensor_field is not None and result.sensor_field.applied),
    )
    return run


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    arguments, docs = _common.start(parser, "Real cameras and real lenses: the self-calibration under each effect real optics add.")
    print(f"versions: {_common.versions()}")
    print(f"the default world, {GROUPS} groups, 1024x1024, f = 1000, skew 0.2, lens k1 -0.05 unless said, lens_model auto")
    started = time.perf_counter()
    tasks = [(effect, seed) for effect in EFFECTS for seed in range(arguments.seeds)]
    with multiprocessing.get_context("spawn").Pool(arguments.workers) as pool:
        runs = pool.map(one_run, tasks)
    header = [
        "effect",
        "runs",
        "max fu, fv error (%)",
        "max u0, v0 error (px)",
        "median z",
        "max z",
        "median RMS px",
        "RMS / reference",
        "frames rejected",
        "vignetting measured",
    ]
    rows = []
    median_rms = {}
    for effect in EFFECTS:
        done = [r for r in runs if r["effect"] == effect and "failure" not in r]
        median_rms[effect] = float(np.median([r["rms"] for r in done])) if done else float("nan")
    accurate = covered = quiet = True
    for effect, (_, _, _, reference) in EFFECTS.items():
        mine = [r for r in runs if r["effect"] == effect]
        done = [r for r in mine if "failure" not in r]
        failed = len(mine) - len(done)
        worst_percent = max((float(np.max(np.abs(r["percent"]))) for r in done), default=float("nan"))
        worst_point = max((float(np.max(np.abs(r["error"][3:]))) for r in done), default=float("nan"))
        z = np.abs(np.concatenate([r["z"] for r in done])) if done else np.array([np.nan])
        ratio = median_rms[effect] / median_rms[reference]
        accurate &= failed == 0 and bool(worst_percent <= LIMIT_PERCENT)
        covered &= failed == 0 and bool(np.median(z) <= LIMIT_MEDIAN_Z)
        quiet &= failed == 0 and bool(ratio <= LIMIT_RMS_RATIO)
        vignetting = [r["vignetting"] for r in done]
        rows.append(
            [
                effect,
                f"{len(mine)}" + (f" ({failed} failed)" if failed else ""),
                f"{worst_percent:.4f}",
                f"{worst_point:.3f}",
                f"{np.median(z):.2f}",
                f"{np.max(z):.1f}",
                f"{median_rms[effect]:.3f}",
                f"{ratio:.2f}",
                f"{sum(r['rejected'] for r in done)}",
                f"{100 * (1 - np.median(vignetting)):.0f} % darker" + (" (divided out)" if any(r["divided"] for r in done) else ""),
            ]
        )
    failures = sorted({r["failure"] for r in runs if "failure" in r})
    print()
    print(" | ".join(header))
    for row in rows:
        print(" | ".join(row))
    for failure in failures:
        print(f"failed: {failure}")
    docs.table(header, rows)
    print(f"\n{len(runs)} runs in {time.perf_counter() - started:.0f} s")
    return docs.report_targets(
        [
            (f"fu and fv within {LIMIT_PERCENT} % of the truth on every run", accurate),
            (f"median |error| / statistical 1-sigma <= {LIMIT_MEDIAN_Z:g} for every effect", covered),
            (f"RMS within {LIMIT_RMS_RATIO}x of the sessions without the photometric field", quiet),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
