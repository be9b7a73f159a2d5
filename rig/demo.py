"""The built-in demonstration: a simulated camera on a simulated stage, calibrated.

Until the acquisition pipeline exists this works at the point level: the fake world gives
the exact projections of plane points in each frame of each group, with pixel noise, and
the calibration core recovers the camera from them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib import PARAMETER_NAMES, TranslationCalibration, calibrate_translation_groups, camera_matrix
from fakes.point_scene import SimulatedMotionSet, simulate_motion_set

DEMO_IMAGE_SIZE = (1280, 1024)
DEMO_CAMERA = {"fu": 1450.0, "fv": 1442.0, "skew": 0.4, "u0": 652.5, "v0": 498.0}


@dataclass(frozen=True)
class DemoRun:
    truth: dict[str, float]
    scene: SimulatedMotionSet
    calibration: TranslationCalibration
    noise_px: float
    seed: int

    def rows(self) -> list[dict[str, float | str]]:
        """One row per intrinsic: truth, linear, refined, refined error and 1-sigma."""
        linear = self.calibration.linear.as_dict()
        refined = self.calibration.refined.as_dict()
        std = self.calibration.refined.std
        return [
            {
                "parameter": name,
                "truth": self.truth[name],
                "linear": linear[name],
                "refined": refined[name],
                "error": refined[name] - self.truth[name],
                "std": std[name],
            }
            for name in PARAMETER_NAMES
        ]

    def as_json(self) -> dict:
        linear, refined = self.calibration.linear, self.calibration.refined
        return {
            "K": refined.K.tolist(),
            **refined.as_dict(),
            "std": refined.std,
            "rms_reprojection_px": refined.rms_px,
            "method": "refined",
            "linear": {"K": linear.K.tolist(), **linear.as_dict(), "condition_number": linear.condition_number},
            "truth": {"K": camera_matrix(**self.truth).tolist(), **self.truth},
            "groups": len(self.scene.groups),
            "noise_px": self.noise_px,
            "seed": self.seed,
        }


def run_demo(seed: int = 0, groups: int = 8, noise_px: float = 0.3, points_per_group: int = 30) -> DemoRun:
    """Simulate ``groups`` orthogonal translation pairs and calibrate from them.

    The noise is Gaussian with ``noise_px`` standard deviation per coordinate.
    """
    if noise_px < 0:
        raise ValueError(f"--noise-px must be zero or positive, got {noise_px}")
    K = camera_matrix(**DEMO_CAMERA)
    width, height = DEMO_IMAGE_SIZE
    scene = simulate_motion_set(
        K, (0.0, 0.0, float(width - 1), float(height - 1)), groups, seed=seed,
        points_per_group=points_per_group, noise_px=noise_px, noise="gaussian",
    )
    calibration = calibrate_translation_groups(scene.groups, image_size=DEMO_IMAGE_SIZE)
    return DemoRun(truth=dict(DEMO_CAMERA), scene=scene, calibration=calibration, noise_px=noise_px, seed=seed)


def stage_to_camera_error_deg(run: DemoRun) -> float:
    """Angle (degrees) between the refined and the true stage-to-camera rotation."""
    relative = run.calibration.refined.stage_to_camera.T @ run.scene.stage_to_camera
    return float(np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1, 1))))
