"""Point-level simulation of orthogonal translation groups (paper 000, section 5).

The camera rides on the stage; each group starts at a base position, views one plane and
moves by two (or three) mutually orthogonal translations. Points are drawn where the plane
is seen in every frame of the group, projected exactly, then perturbed by pixel noise.
No rendering: this is the measurement model the calibration core assumes, used by the
demo, the tests and the paper-table benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calib.camera import ideal_coordinates, project


@dataclass(frozen=True)
class SimulatedGroup:
    """One group as the calibration sees it, plus the truth behind it.

    ``base_points`` (N, 2) and ``moved_points`` (M, N, 2) are noisy pixels;
    ``moves_mm`` (M, 3) are the stage translations in stage axes; the camera-frame
    translations of the scene points are ``translations_camera_mm`` (M, 3) = -R moves;
    the plane is n^T X = d in the base camera frame.
    """

    base_points: np.ndarray
    moved_points: np.ndarray
    moves_mm: np.ndarray
    translations_camera_mm: np.ndarray
    plane_normal: np.ndarray
    plane_distance_mm: float
    true_base_points: np.ndarray
    true_moved_points: np.ndarray
    points_camera_mm: np.ndarray


@dataclass(frozen=True)
class SimulatedMotionSet:
    """The truth (K, stage-to-camera rotation) and the simulated groups."""

    K: np.ndarray
    stage_to_camera: np.ndarray
    image_bounds: tuple[float, float, float, float]
    groups: list[SimulatedGroup]
    distortion: np.ndarray | None = None

    @property
    def image_size(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.image_bounds
        return (x1 - x0, y1 - y0)

    @property
    def image_center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.image_bounds
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def random_orthogonal_directions(
    rng: np.random.Generator, count: int = 2, angle_range_deg: tuple[float, float] = (90.0, 90.0)
) -> np.ndarray:
    """(count, 3) unit directions, uniformly oriented; the second makes an angle drawn from
    ``angle_range_deg`` with the first (90 = orthogonal); a third is orthogonal to both."""
    first = _unit(rng.normal(size=3))
    perpendicular = rng.normal(size=3)
    perpendicular = _unit(perpendicular - first * (first @ perpendicular))
    angle = np.radians(rng.uniform(*angle_range_deg))
    second = np.cos(angle) * first + np.sin(angle) * perpendicular
    directions = [first, second]
    if count == 3:
        directions.append(_unit(np.cross(first, perpendicular)))
    return np.array(directions[:count])


def random_plane(rng: np.random.Generator, distance_range_mm: tuple[float, float], max_tilt_deg: float) -> tuple[np.ndarray, float]:
    """A plane n^T X = d in front of the camera: d drawn from the range, the normal tilted
    from the optical axis by up to ``max_tilt_deg`` about a random axis in the image plane."""
    axis_angle = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
    tilt = np.radians(rng.uniform(0.0, max_tilt_deg))
    normal = Rotation.from_rotvec(axis * tilt).apply([0.0, 0.0, 1.0])
    return normal, float(rng.uniform(*distance_range_mm))


def _visible(pixels: np.ndarray, depth: np.ndarray, bounds: tuple[float, float, float, float]) -> np.ndarray:
    x0, y0, x1, y1 = bounds
    return (depth > 0) & (pixels[..., 0] >= x0) & (pixels[..., 0] <= x1) & (pixels[..., 1] >= y0) & (pixels[..., 1] <= y1)


def simulate_group(
    K: np.ndarray,
    stage_to_camera: np.ndarray,
    translations_camera_mm: np.ndarray,
    plane: tuple[np.ndarray, float],
    bounds: tuple[float, float, float, float],
    points: int,
    noise_px: float,
    noise: str,
    rng: np.random.Generator,
    distortion: np.ndarray | None = None,
    lens_model: str = "opencv",
) -> SimulatedGroup:
    """Draw ``points`` plane points seen in the base frame and every moved frame."""
    normal, distance = plane
    K_inverse = np.linalg.inv(K)
    x0, y0, x1, y1 = bounds
    kept: list[np.ndarray] = []
    for _ in range(1000):
        pixels = rng.uniform([x0, y0], [x1, y1], size=(4 * points, 2))
        if lens_model == "fisheye":  # a pinhole's rays would leave the fisheye's wide field empty
            rays = np.column_stack([ideal_coordinates(pixels, K, distortion, lens_model), np.ones(len(pixels))])
        else:
            rays = np.column_stack([pixels, np.ones(len(pixels))]) @ K_inverse.T
        depth_scale = distance / (rays @ normal)
        candidates = rays * depth_scale[:, None]
        moved = candidates[None, :, :] + translations_camera_mm[:, None, :]
        seen = (
            (depth_scale > 0)
            & _visible(project(K, candidates, distortion, lens_model), candidates[:, 2], bounds)
            & np.all(_visible(project(K, moved, distortion, lens_model), moved[..., 2], bounds), axis=0)
        )
        kept.extend(candidates[seen])
        if len(kept) >= points:
            break
    if len(kept) < points:
        raise ValueError("the plane is not visible in every frame of the group; shorten the moves")
    scene_points = np.array(kept[:points])
    true_base = project(K, scene_points, distortion, lens_model)
    true_moved = project(K, scene_points[None, :, :] + translations_camera_mm[:, None, :], distortion, lens_model)

    def perturb(values: np.ndarray) -> np.ndarray:
        if noise == "uniform":
            return values + rng.uniform(-noise_px, noise_px, size=values.shape)
        if noise == "gaussian":
            return values + rng.normal(0.0, noise_px, size=values.shape)
        raise ValueError(f"noise must be 'uniform' or 'gaussian', got {noise!r}")

    return SimulatedGroup(
        base_points=perturb(true_base),
        moved_points=perturb(true_moved),
        moves_mm=-translations_camera_mm @ stage_to_camera,
        translations_camera_mm=translations_camera_mm,
        plane_normal=normal,
        plane_distance_mm=distance,
        true_base_points=true_base,
        true_moved_points=true_moved,
        points_camera_mm=scene_points,
    )


def simulate_motion_set(
    K: np.ndarray,
    image_bounds: tuple[float, float, float, float],
    groups: int,
    seed: int | np.random.Generator = 0,
    points_per_group: int = 20,
    noise_px: float = 0.0,
    noise: str = "uniform",
    group_size: int = 2,
    angle_range_deg: tuple[float, float] = (90.0, 90.0),
    distance_range_mm: tuple[float, float] = (800.0, 1200.0),
    max_tilt_deg: float = 45.0,
    length_range_mm: tuple[float, float] = (100.0, 300.0),
    stage_to_camera: np.ndarray | None = None,
    directions_camera: list[np.ndarray] | None = None,
    distortion: np.ndarray | None = None,
    lens_model: str = "opencv",
) -> SimulatedMotionSet:
    """The benchmark geometry of issue 2 (paper 000 section 5 leaves it unstated).

    Each group has a fresh plane 800-1200 mm away with its normal tilted up to 45 degrees,
    ``group_size`` translations 100-300 mm long in random mutually orthogonal directions
    (independent groups), and ``points_per_group`` points. ``noise`` "uniform" adds
    U(-noise_px, noise_px) to each coordinate, as the paper does; "gaussian" N(0, noise_px).
    ``stage_to_camera`` (3, 3) rotates stage axes into camera axes (random when omitted).
    ``directions_camera`` fixes the translation directions per group instead of drawing them.
    ``distortion`` (k1, k2, p1, p2[, k3]) bends the projections (OpenCV convention), or the
    fisheye's k1..k4 with ``lens_model="fisheye"`` (``calib.camera``).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if stage_to_camera is None:
        stage_to_camera = Rotation.random(random_state=rng.integers(2**32)).as_matrix()
    simulated = []
    for group in range(groups):
        if directions_camera is None:
            directions = random_orthogonal_directions(rng, group_size, angle_range_deg)
        else:
            directions = np.array([_unit(np.asarray(d, float)) for d in directions_camera[group]])
        lengths = rng.uniform(*length_range_mm, size=len(directions))
        plane = random_plane(rng, distance_range_mm, max_tilt_deg)
        simulated.append(
            simulate_group(
                K,
                stage_to_camera,
                directions * lengths[:, None],
                plane,
                image_bounds,
                points_per_group,
                noise_px,
                noise,
                rng,
                distortion,
                lens_model,
            )
        )
    return SimulatedMotionSet(
        K=K,
        stage_to_camera=stage_to_camera,
        image_bounds=image_bounds,
        groups=simulated,
        distortion=None if distortion is None else np.asarray(distortion, float),
    )
