"""A stage that is not the perfect stage of the point-level simulator: its axis map is off
(squareness, scale), its positions repeat only to a repeatability, and the carriage tilts a
little as it moves. The observations are made by that stage while the calibration is told
the commanded moves, as on a real rig."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calib.camera import project
from calib.selfcal.refine import Observations
from calib.selfcal.stage_geometry import StageGeometry
from fakes.point_scene import SimulatedMotionSet


@dataclass(frozen=True)
class StageErrors:
    """The true stage: its axis map, the 1-sigma of each position along each axis (mm), and
    the 1-sigma of the camera's rotation about each of its axes at each frame (radians)."""

    geometry: StageGeometry = field(default_factory=StageGeometry)
    repeatability_mm: float = 0.0
    rotation_rad: float = 0.0


def observe(scene: SimulatedMotionSet, errors: StageErrors, noise_px: float, rng: np.random.Generator) -> list[Observations]:
    """Every group of ``scene`` seen through the imperfect stage, with Gaussian pixel noise;
    each group's ``moves_mm`` are the commanded ones (what the stage reports)."""
    M = errors.geometry.axis_map()
    R = scene.stage_to_camera
    groups = []
    for group in scene.groups:
        commanded = np.asarray(group.moves_mm, float)
        position_error = rng.normal(0.0, errors.repeatability_mm, size=(len(commanded) + 1, 3))
        true_moves = (commanded + position_error[1:] - position_error[0]) @ M.T
        turns = Rotation.from_rotvec(rng.normal(0.0, errors.rotation_rad, size=(len(commanded) + 1, 3))).as_matrix()
        # Each frame: the points after its true displacement, seen by the camera as it is turned then.
        displacements = np.concatenate([np.zeros((1, 3)), true_moves])
        camera_points = np.einsum("fij,fnj->fni", turns, group.points_camera_mm[None] - (displacements @ R.T)[:, None, :])
        pixels = project(scene.K, camera_points.reshape(-1, 3), scene.distortion).reshape(len(displacements), -1, 2)
        pixels = pixels + rng.normal(0.0, noise_px, size=pixels.shape)
        base, moved = pixels[0], pixels[1:]
        groups.append(Observations(base, moved, commanded))
    return groups
