"""Bundle adjustment of translation self-calibration over every observed point.

Beyond paper 000: the stage directions are known, not only orthogonal, so the focus of
expansion of a stage move delta is K R delta, with R the rotation from stage axes to camera
axes. The unknowns are K (all five), optional radial-tangential distortion (k1, k2, p1, p2,
OpenCV's convention), R, one plane per group and the points on it; the known stage moves
(mm) fix the metric scale. Residuals are reprojection errors in every frame, minimised by
Levenberg-Marquardt with the points eliminated by the Schur complement (``schur``). The
linear solution seeds it.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np
import scipy.linalg
import scipy.sparse

from calib.camera import (
    OPENCV_COEFFICIENT_NAMES,
    PARAMETER_NAMES,
    CameraModel,
    Intrinsics,
    camera_matrix,
    coefficient_names,
    distort,
    distortion_jacobian,
    ideal_coordinates,
    intrinsic_parameters,
    pixels_from_normalised,
    project,
)
from calib.geometry.homography import fit_homography
from calib.selfcal.linear import focus_of_expansion, linear_intrinsics, sigma_from_minors
from calib.selfcal.schur import BlockStructure, BlockSystem, levenberg_marquardt

# The lens coefficients the refinement can estimate, in OpenCV's order: k1 k2 p1 p2 (the
# default), with k3 (OpenCV's 5), with k3 and the rational k4 (6: OpenCV's 8 with k5 k6 held
# at zero, as its CALIB_FIX_K5 | CALIB_FIX_K6 does) or with k4 k5 k6 (8). All three of
# k4 k5 k6 are rank deficient on the fields this rig sees (a rendered 1024x1024 rational lens
# at f = 1000: one seed of two), the numerator's and the denominator's series cancelling.
# Any of those with the thin prism's s1..s4 (OpenCV's 12, the rest held at zero) is given as
# the tuple of the coefficients' indices in OpenCV's 12 (``with_prism``).
LENS_COEFFICIENT_NAMES = OPENCV_COEFFICIENT_NAMES
DISTORTION_NAMES = LENS_COEFFICIENT_NAMES[:4]
ESTIMATED_COEFFICIENT_COUNTS = (4, 5, 6, 8)
PRISM_INDICES = (8, 9, 10, 11)
DISTORTION_NAMES_INDICES = (0, 1, 2, 3)  # k1 k2 p1 p2, in OpenCV's array and the fisheye's k1..k4 alike


# What a refinement is asked to estimate of the lens: False a pinhole, True k1 k2 p1 p2, a count
# of OpenCV's coefficients (ESTIMATED_COEFFICIENT_COUNTS), the indices of OpenCV's 12 it
# estimates (a count's with the thin prism's), or FISHEYE: Kannala-Brandt's k1..k4.
LensChoice = bool | int | str | tuple[int, ...]
FISHEYE = "fisheye"


def lens_family(with_distortion: LensChoice) -> str:
    """The lens model of ``calib.camera`` a choice refines: "fisheye" or "opencv"."""
    return FISHEYE if with_distortion == FISHEYE else "opencv"


def estimated_indices(with_distortion: LensChoice) -> tuple[int, ...]:
    """The coefficients a refinement estimates, as indices into its lens model's array (OpenCV's
    12, or the fisheye's 4): none for a pinhole (False), k1 k2 p1 p2 (True), the first n for a
    count n (4, 5, 6 or 8), the fisheye's four, or the indices given."""
    if isinstance(with_distortion, bool):
        return DISTORTION_NAMES_INDICES if with_distortion else ()
    if with_distortion == FISHEYE:
        return DISTORTION_NAMES_INDICES
    if isinstance(with_distortion, str):
        raise ValueError(f"the refinement estimates OpenCV's lens coefficients or the {FISHEYE!r} model, not {with_distortion!r}")
    if isinstance(with_distortion, tuple):
        indices = tuple(sorted(set(with_distortion)))
        if not set(DISTORTION_NAMES_INDICES) <= set(indices) or not set(indices) <= set(range(12)):
            raise ValueError(f"the refinement estimates k1 k2 p1 p2 and any of OpenCV's 12 beside them, not indices {with_distortion}")
        return indices
    if with_distortion not in (0, *ESTIMATED_COEFFICIENT_COUNTS):
        raise ValueError(f"the refinement estimates 4, 5, 6 or 8 lens coefficients (k1 k2 p1 p2 k3 k4 k5 k6), not {with_distortion}")
    return tuple(range(int(with_distortion)))


def with_prism(with_distortion: LensChoice) -> tuple[int, ...]:
    """An OpenCV choice with the thin prism's s1..s4 estimated too."""
    return tuple(sorted(set(estimated_indices(with_distortion) or DISTORTION_NAMES_INDICES) | set(PRISM_INDICES)))


def distortion_terms(with_distortion: LensChoice) -> int:
    """How many lens coefficients a refinement estimates (``estimated_indices``)."""
    return len(estimated_indices(with_distortion))


def coefficient_count(with_distortion: LensChoice) -> int:
    """The length of a refinement's ``distortion``: its model's array up to the last
    coefficient estimated (12 with the thin prism), 0 for a pinhole."""
    indices = estimated_indices(with_distortion)
    return max(indices) + 1 if indices else 0


def distortion_names(with_distortion: LensChoice) -> tuple[str, ...]:
    names = coefficient_names(lens_family(with_distortion))
    return tuple(names[i] for i in estimated_indices(with_distortion))


def _seeded(coefficients: np.ndarray, with_distortion: LensChoice) -> np.ndarray:
    """The estimated coefficients of a model of the same family seeded by an earlier model's
    array (zeros for coefficients it did not have)."""
    values = np.asarray(coefficients, float).ravel()
    padded = np.concatenate([values, np.zeros(max(0, 12 - len(values)))])
    return padded[list(estimated_indices(with_distortion))]


_SKEW = 2  # index of the skew in the parameter vector (fu, fv, skew, u0, v0, ...)
_GLOBAL_INTRINSIC = len(PARAMETER_NAMES)
# The solver stops after a step that moved the unknowns by under this share of their 1-sigma
# (``schur.levenberg_marquardt``): three evaluations instead of four, and two Jacobians, the
# estimates within 0.0012 sigma and the 1-sigma the same (measured over ten paper-camera and
# six realistic-camera renders).
CONVERGED_STEP_SIGMAS = 0.1


class TranslationGroup(Protocol):
    """What the refinement reads of a group (any object with these attributes).

    ``base_points`` (N, 2) pixels in the group's base frame; ``moved_points`` (M, N, 2)
    pixels of the same points after each stage move, NaN where a point was not seen;
    ``moves_mm`` (M, 3) the stage moves from the base position, in stage axes, mm.
    """

    @property
    def base_points(self) -> np.ndarray: ...

    @property
    def moved_points(self) -> np.ndarray: ...

    @property
    def moves_mm(self) -> np.ndarray: ...


@dataclass(frozen=True)
class Observations:
    """A group's observations as the refinement holds them; see ``TranslationGroup``."""

    base_points: np.ndarray
    moved_points: np.ndarray
    moves_mm: np.ndarray


@dataclass(frozen=True)
class RefinedSolution(Intrinsics):
    """The refined intrinsics with their 1-sigma standard deviations.

    ``std`` maps each of fu, fv, skew, u0, v0 (and the lens coefficients estimated) to its
    standard deviation from the Jacobian at the solution, scaled by the residual variance.
    ``distortion`` is (k1, k2, p1, p2), with k3 or k3-k6 when those were estimated (zeros
    when none was); ``stage_to_camera`` the
    (3, 3) rotation; ``planes`` (G, 3) holds n / d of each group's plane (n^T X = d, base
    camera frame); ``frame_rms_px`` per group, the RMS reprojection error of the base frame
    then each moved frame; ``covariance`` is that of the intrinsic parameters, in the
    order fu, fv, skew, u0, v0, then the distortion coefficients if estimated.
    """

    std: dict[str, float]
    distortion: np.ndarray
    stage_to_camera: np.ndarray
    planes: np.ndarray
    rms_px: float
    frame_rms_px: list[np.ndarray]
    covariance: np.ndarray
    seed: Intrinsics
    seed_rms_px: float
    evaluations: int
    # Every observation: its group (index into the refined groups), frame (0 the base, then
    # each move), observed pixel (N, 2) and reprojection residual, model - observed (N, 2).
    observation_group: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    observation_frame: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    observed_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    residual_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    # The whole solution vector (intrinsics, distortion, rotation, planes, points), for
    # ``input_sensitivities``.
    unknowns: np.ndarray = field(default_factory=lambda: np.empty(0))
    lens_model: str = "opencv"  # calib.camera's lens model ``distortion`` is of: "opencv" or "fisheye"

    def camera_model(self, image_size: tuple[int, int]) -> CameraModel:
        """The refined camera with its covariance (``std`` names its parameters, in order)."""
        return CameraModel(
            self.K,
            np.asarray(self.distortion, float),
            image_size,
            np.asarray(self.covariance, float),
            tuple(self.std),
            lens_model=self.lens_model,
        )


class _Layout:
    """Where each unknown sits in the parameter vector and which residuals it touches."""

    def __init__(self, groups: Sequence[Observations], with_distortion: LensChoice) -> None:
        self.terms = distortion_terms(with_distortion)
        self.indices = list(estimated_indices(with_distortion))
        self.coefficient_count = coefficient_count(with_distortion)
        self.lens_model = lens_family(with_distortion)
        self.with_distortion = self.terms > 0
        self.distortion_slice = slice(_GLOBAL_INTRINSIC, _GLOBAL_INTRINSIC + self.terms)
        self.rotation_slice = slice(self.distortion_slice.stop, self.distortion_slice.stop + 3)
        self.global_count = self.rotation_slice.stop
        self.plane_start = self.global_count
        self.point_start = self.plane_start + 3 * len(groups)
        self.point_offsets = np.cumsum([0] + [len(g.base_points) for g in groups])
        self.size = self.point_start + 2 * int(self.point_offsets[-1])
        # Observation list: (group, frame, point) for every finite pixel; frame 0 is the base.
        group_ids, frame_ids, point_ids, pixels, moves = [], [], [], [], []
        for g, obs in enumerate(groups):
            frames = np.concatenate([obs.base_points[None], obs.moved_points], axis=0)
            frame_moves = np.concatenate([np.zeros((1, 3)), obs.moves_mm], axis=0)
            for f, frame in enumerate(frames):
                seen = np.flatnonzero(np.all(np.isfinite(frame), axis=1))
                group_ids.append(np.full(len(seen), g))
                frame_ids.append(np.full(len(seen), f))
                point_ids.append(self.point_offsets[g] + seen)
                pixels.append(frame[seen])
                moves.append(np.repeat(frame_moves[f][None], len(seen), axis=0))
        self.group = np.concatenate(group_ids)
        self.frame = np.concatenate(frame_ids)
        self.point = np.concatenate(point_ids)
        self.pixels = np.concatenate(pixels)
        self.moves = np.concatenate(moves)

    def observations(self, start: int, stop: int) -> _Layout:
        """The same layout restricted to observations start..stop (for ``_project``)."""
        part = copy.copy(self)
        part.__dict__.pop("jacobian_structure", None)
        part.group, part.frame, part.point = self.group[start:stop], self.frame[start:stop], self.point[start:stop]
        part.pixels, part.moves = self.pixels[start:stop], self.moves[start:stop]
        return part

    @functools.cached_property
    def jacobian_structure(self) -> tuple[np.ndarray, np.ndarray]:
        """(column indices, row pointers) of the sparse Jacobian. Each residual row depends on
        the global unknowns, its group's plane and its point: a fixed number of columns per
        row. Built only for the sparse Jacobian (the solver's steps use dense blocks): it is
        34 MB at 96 frames."""
        rows = 2 * len(self.pixels)
        observation = np.arange(rows) // 2
        columns = np.concatenate(
            [
                np.broadcast_to(np.arange(self.global_count), (rows, self.global_count)),
                self.plane_start + 3 * self.group[observation][:, None] + np.arange(3),
                self.point_start + 2 * self.point[observation][:, None] + np.arange(2),
            ],
            axis=1,
        )
        return columns.ravel(), np.arange(rows + 1) * columns.shape[1]


def _unpack(x: np.ndarray, layout: _Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    K = camera_matrix(*x[:_GLOBAL_INTRINSIC])
    if layout.with_distortion:
        distortion = np.zeros(layout.coefficient_count)
        distortion[layout.indices] = x[layout.distortion_slice]
    else:
        distortion = np.zeros(4)
    R, dR = cv2.Rodrigues(x[layout.rotation_slice])
    planes = x[layout.plane_start : layout.point_start].reshape(-1, 3)
    points = x[layout.point_start :].reshape(-1, 2)
    return K, distortion, R, dR.reshape(3, 3, 3), planes, points


def _moved_camera_points(solution: RefinedSolution, group: int, base_pixels: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
    """(N, 3) the scene points behind base-frame pixels of ``group``, in the camera frame
    after the stage move ``move_mm``, by the refined model (lens, plane, rotation)."""
    return _moved_ideal_points(
        solution, group, ideal_coordinates(base_pixels, solution.K, solution.distortion, solution.lens_model), move_mm
    )


def _moved_ideal_points(solution: RefinedSolution, group: int, ideal: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
    rays = np.column_stack([ideal, np.ones(len(ideal))])
    return rays / (rays @ solution.planes[group])[:, None] - solution.stage_to_camera @ np.asarray(move_mm, float)


def transfer_points(solution: RefinedSolution, group: int, base_pixels: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
    """Where base-frame pixels of ``group`` (index into the refined groups) appear after the
    stage move ``move_mm``, by the refined model: lens, plane and stage-to-camera rotation."""
    return transfer_ideal(solution, group, ideal_coordinates(base_pixels, solution.K, solution.distortion, solution.lens_model), move_mm)


def transfer_ideal(solution: RefinedSolution, group: int, ideal: np.ndarray, move_mm: np.ndarray) -> np.ndarray:
    """``transfer_points`` of base pixels given by their (N, 2) ideal normalised coordinates
    (the lens already undone, which is most of the cost for many pixels)."""
    return project(solution.K, _moved_ideal_points(solution, group, ideal, move_mm), solution.distortion, solution.lens_model)


def _camera_points(x: np.ndarray, layout: _Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per observation: the base-frame ray (x, y, 1) of its point, the point's depth along it
    and the point in its own frame's camera coordinates (mm), (n, 3), (n,), (n, 3)."""
    _, _, R, _, planes, points = _unpack(x, layout)
    rays = np.column_stack([points[layout.point], np.ones(len(layout.point))])
    depth = 1.0 / np.sum(rays * planes[layout.group], axis=1)
    # The camera rides the stage: a stage move delta shifts scene points by -R delta.
    return rays, depth, rays * depth[:, None] - layout.moves @ R.T


JacobianBlocks = tuple[np.ndarray, np.ndarray, np.ndarray]


def _project(x: np.ndarray, layout: _Layout, with_jacobian: bool) -> tuple[np.ndarray, JacobianBlocks | None]:
    """Pixels of every observation, and optionally the Jacobian as its dense blocks per
    observation: (n, 2, globals), (n, 2, 3) its group's plane, (n, 2, 2) its point."""
    K, distortion, _, dR, planes, _ = _unpack(x, layout)
    rays, depth, camera_points = _camera_points(x, layout)
    plane = planes[layout.group]
    inverse_z = 1.0 / camera_points[:, 2]
    x_n = camera_points[:, 0] * inverse_z
    y_n = camera_points[:, 1] * inverse_z
    normalised = np.column_stack([x_n, y_n])
    distorted = distort(normalised, distortion, layout.lens_model)
    pixels = pixels_from_normalised(K, distorted)
    if not with_jacobian:
        return pixels, None
    count = len(layout.point)
    x_d, y_d = distorted[:, 0], distorted[:, 1]
    d_point3, d_coefficients = _pixel_derivatives(K, distortion, camera_points, layout.lens_model)
    d_coefficients = d_coefficients[:, :, layout.indices] if layout.with_distortion else d_coefficients
    d_pixel = np.array([[K[0, 0], K[0, 1]], [0.0, K[1, 1]]])
    # X = r / (q . r): derivatives of the scene point w.r.t. the point's (x, y) and the plane q.
    d_depth = -(depth**2)[:, None] * rays
    d_scene_plane = d_depth[:, :, None] * rays[:, None, :]
    d_scene_xy = d_depth[:, :, None] * plane[:, None, :2]
    d_scene_xy[:, 0, 0] += depth
    d_scene_xy[:, 1, 1] += depth
    blocks = [np.zeros((count, 2, _GLOBAL_INTRINSIC))]
    blocks[0][:, 0, 0] = x_d
    blocks[0][:, 0, 2] = y_d
    blocks[0][:, 0, 3] = 1.0
    blocks[0][:, 1, 1] = y_d
    blocks[0][:, 1, 4] = 1.0
    if layout.with_distortion:
        blocks.append(d_pixel @ d_coefficients)
    # d(R delta)/d(rotvec_k) = dR_k delta, and the point moves by minus that.
    d_rotation = -np.tensordot(layout.moves, dR, axes=([1], [2])).transpose(0, 2, 1)
    blocks.append(d_point3 @ d_rotation)
    global_block = np.concatenate(blocks, axis=2)
    # Batched products: numpy's einsum took three times as long on these small blocks.
    plane_block = d_point3 @ d_scene_plane
    point_block = d_point3 @ d_scene_xy
    return pixels, (global_block, plane_block, point_block)


def _pixel_derivatives(
    K: np.ndarray, distortion: np.ndarray, camera_points: np.ndarray, lens_model: str = "opencv"
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2, 3) derivative of each pixel with respect to its camera-frame point, and the
    (n, 2, C) derivative of the distorted normalised point with respect to the lens coefficients."""
    inverse_z = 1.0 / camera_points[:, 2]
    normalised = camera_points[:, :2] * inverse_z[:, None]
    d_distorted, d_coefficients = distortion_jacobian(normalised, distortion, lens_model)
    d_normalised = np.zeros((len(camera_points), 2, 3))
    d_normalised[:, 0, 0] = inverse_z
    d_normalised[:, 1, 1] = inverse_z
    d_normalised[:, :, 2] = -normalised * inverse_z[:, None]
    d_pixel = np.array([[K[0, 0], K[0, 1]], [0.0, K[1, 1]]])
    return d_pixel @ (d_distorted @ d_normalised), d_coefficients


def _residuals(x: np.ndarray, layout: _Layout) -> np.ndarray:
    return (_project(x, layout, False)[0] - layout.pixels).ravel()


# The Jacobian blocks are computed this many observations at a time: their intermediates
# for every observation at once were three times the blocks themselves (61 MB at 96 frames).
JACOBIAN_CHUNK_OBSERVATIONS = 8192


def _jacobian_blocks(x: np.ndarray, layout: _Layout) -> JacobianBlocks:
    count = len(layout.point)
    if count <= JACOBIAN_CHUNK_OBSERVATIONS:
        blocks = _project(x, layout, True)[1]
        assert blocks is not None
        return blocks
    whole: list[np.ndarray] = []
    for start in range(0, count, JACOBIAN_CHUNK_OBSERVATIONS):
        stop = min(start + JACOBIAN_CHUNK_OBSERVATIONS, count)
        part = _project(x, layout.observations(start, stop), True)[1]
        assert part is not None
        whole = whole or [np.empty((count, *block.shape[1:])) for block in part]
        for target, block in zip(whole, part, strict=True):
            target[start:stop] = block
    return whole[0], whole[1], whole[2]


def _jacobian(x: np.ndarray, layout: _Layout) -> scipy.sparse.csr_matrix:
    """The sparse Jacobian (2 rows an observation)."""
    global_block, plane_block, point_block = _jacobian_blocks(x, layout)
    rows = 2 * len(layout.point)
    values = np.concatenate([b.reshape(rows, -1) for b in (global_block, plane_block, point_block)], axis=1).ravel()
    return scipy.sparse.csr_matrix((values, *layout.jacobian_structure), shape=(rows, layout.size))


def _rotation_from_foes(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Kabsch: the rotation taking stage directions onto camera directions, (3, 3)."""
    M = sum(np.outer(camera, stage) for stage, camera in pairs)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def fit_group_homographies(groups: Sequence[TranslationGroup], robust: bool = False) -> list[list[np.ndarray]]:
    """The base->moved homography of every moved frame of every group."""
    return [[fit_homography(g.base_points, moved, robust=robust).H for moved in g.moved_points] for g in groups]


def initial_parameters(
    groups: Sequence[Observations], homographies: list[list[np.ndarray]], K: np.ndarray, with_distortion: LensChoice
) -> np.ndarray:
    """Seed vector: K, zero distortion, R by Kabsch on the FOE directions (sign fixed by the
    plane being in front of the camera), each plane from its homographies, points from the
    base-frame pixels."""
    K_inverse = np.linalg.inv(K)
    direction_pairs = []
    frame_data = []
    for g, H_group in zip(groups, homographies, strict=True):
        base_h = np.column_stack([g.base_points, np.ones(len(g.base_points))])
        base_h = base_h[np.all(np.isfinite(base_h), axis=1)]
        for H, move in zip(H_group, g.moves_mm, strict=True):
            H = np.asarray(H, float)
            sigma = sigma_from_minors(H)
            e, a = focus_of_expansion(H, sigma)
            # a ~ K^-T n / d and a.m = d / Z > 0 for points in front, fixing the sign of e.
            if np.mean(base_h @ a) < 0:
                e = -e
            camera_direction = K_inverse @ e
            camera_direction /= np.linalg.norm(camera_direction)
            stage_direction = -move / np.linalg.norm(move)
            direction_pairs.append((stage_direction, camera_direction))
            frame_data.append(K_inverse @ (H / sigma - np.eye(3)) @ K)
    R = _rotation_from_foes(direction_pairs)
    planes = []
    index = 0
    for g in groups:
        estimates = []
        for move in g.moves_mm:
            t = -R @ move
            estimates.append(frame_data[index].T @ t / (t @ t))
            index += 1
        planes.append(np.mean(estimates, axis=0))
    # The points' rays through the seed's lens: none, or the equidistant fisheye (its k1..k4 at 0).
    points = [ideal_coordinates(g.base_points, K, np.zeros(4), lens_family(with_distortion)) for g in groups]
    parts = [intrinsic_parameters(K), np.zeros(distortion_terms(with_distortion))]
    parts.append(cv2.Rodrigues(R)[0].ravel())
    parts.append(np.concatenate(planes))
    parts.append(np.concatenate(points).ravel())
    return np.concatenate(parts)


def _parameters_from_solution(groups: Sequence[Observations], solution: RefinedSolution, with_distortion: LensChoice) -> np.ndarray:
    """Seed vector continuing from an earlier refinement of the same groups (its lens model
    grown or shrunk to the one asked for; from the other family, its K, rotation, planes and
    points with the asked family's coefficients at zero)."""
    same_family = lens_family(with_distortion) == solution.lens_model
    coefficients = solution.distortion if same_family else np.zeros(0)
    parts = [intrinsic_parameters(solution.K), _seeded(coefficients, with_distortion)]
    parts.append(cv2.Rodrigues(solution.stage_to_camera)[0].ravel())
    parts.append(np.ravel(solution.planes))
    lens = (solution.distortion, solution.lens_model) if distortion_terms(with_distortion) else (np.zeros(4), "opencv")
    rays = [ideal_coordinates(g.base_points, solution.K, *lens) for g in groups]
    parts.append(np.concatenate(rays).ravel())
    return np.concatenate(parts)


def _as_observations(groups: Sequence[TranslationGroup]) -> list[Observations]:
    converted = []
    for number, g in enumerate(groups, start=1):
        base = np.asarray(g.base_points, float).reshape(-1, 2)
        moved = np.asarray(g.moved_points, float)
        moves = np.asarray(g.moves_mm, float).reshape(-1, 3)
        if moved.shape != (len(moves), len(base), 2):
            raise ValueError(
                f"group {number}: moved_points has shape {moved.shape}, expected {(len(moves), len(base), 2)}"
                " (one frame per move, one row per base point)"
            )
        if np.any(np.linalg.norm(moves, axis=1) == 0):
            raise ValueError(f"group {number} has a zero stage move")
        if np.isnan(base).any():
            raise ValueError(f"group {number}: every base point must be observed (NaN in base_points)")
        converted.append(Observations(base, moved, moves))
    return converted


def _undamped_system(x: np.ndarray, layout: _Layout, group_count: int) -> tuple[BlockSystem, JacobianBlocks]:
    """The normal equations at ``x`` with the points eliminated, and the Jacobian blocks they
    were built from."""
    blocks = _jacobian_blocks(x, layout)
    structure = BlockStructure(layout.group, layout.point, group_count, int(layout.point_offsets[-1]))
    system = BlockSystem(structure, blocks, np.zeros(2 * len(layout.point)))
    system.factor_with(0.0)
    return system, blocks


def frame_rms(residuals: np.ndarray, layout: _Layout, group_count: int) -> list[np.ndarray]:
    squared = residuals.reshape(-1, 2) ** 2
    result = []
    for g in range(group_count):
        in_group = layout.group == g
        frames = int(layout.frame[in_group].max()) + 1
        values = np.full(frames, np.nan)
        for f in range(frames):
            chosen = in_group & (layout.frame == f)
            if chosen.any():
                values[f] = np.sqrt(np.mean(np.sum(squared[chosen], axis=1)))
        result.append(values)
    return result


def refine(
    groups: Sequence[TranslationGroup],
    seed: Intrinsics | np.ndarray | None = None,
    with_distortion: LensChoice = False,
    image_size: tuple[float, float] | None = None,
    image_center: tuple[float, float] | None = None,
    homographies: list[list[np.ndarray]] | None = None,
    fixed_skew: float | None = None,
) -> RefinedSolution:
    """Refined intrinsics from every observed point of the groups (see ``TranslationGroup``).

    ``seed`` is a K or Intrinsics to start from (a RefinedSolution of the same groups seeds
    every unknown, not only K); omitted, the linear solution of
    ``calib.selfcal.linear.linear_intrinsics`` on the groups' homographies is used (which needs
    ``image_size`` for its normalisation). ``homographies`` may pass the base->moved
    homographies already fitted, one list per group. ``fixed_skew`` holds the skew at that
    value (for consumers that cannot apply skew: the model refitted with skew 0, not the skew
    dropped); its std is then 0 and the covariance's skew row and column are zero.
    ``with_distortion``: see ``distortion_terms``.
    """
    observations = _as_observations(groups)
    if homographies is None:
        homographies = fit_group_homographies(observations)
    if seed is None:
        seed = linear_intrinsics(homographies, image_size=image_size, image_center=image_center)
    seed_K = seed.K if isinstance(seed, Intrinsics) else np.asarray(seed, float)
    layout = _Layout(observations, with_distortion)
    if isinstance(seed, RefinedSolution) and len(seed.planes) == len(observations):
        x0 = _parameters_from_solution(observations, seed, with_distortion)
    else:
        x0 = initial_parameters(observations, homographies, seed_K, with_distortion)
    free = np.ones(layout.size, bool)
    if fixed_skew is not None:
        free[_SKEW] = False
        x0[_SKEW] = fixed_skew

    def full(x_free: np.ndarray) -> np.ndarray:
        if fixed_skew is None:
            return x_free  # every unknown is free: no copy on the solver's hot path
        x = x0.copy()
        x[free] = x_free
        return x

    free_globals = free[: layout.global_count]

    def jacobian_blocks(x_free: np.ndarray) -> JacobianBlocks:
        global_block, plane_block, point_block = _jacobian_blocks(full(x_free), layout)
        return (global_block if fixed_skew is None else global_block[:, :, free_globals]), plane_block, point_block

    seed_residuals = _residuals(x0, layout)
    structure = BlockStructure(layout.group, layout.point, len(observations), int(layout.point_offsets[-1]))
    result = levenberg_marquardt(
        lambda x_free: _residuals(full(x_free), layout),
        jacobian_blocks,
        x0[free],
        structure,
        converged_step_sigmas=CONVERGED_STEP_SIGMAS,
    )
    K, distortion, R, _, planes, _ = _unpack(full(result.x), layout)
    names = PARAMETER_NAMES + distortion_names(with_distortion)
    dof = max(len(result.residuals) - len(result.x), 1)
    free_names = int(free[: len(names)].sum())
    result.system.factor_with(0.0)
    covariance_free = result.system.covariance(float(result.residuals @ result.residuals) / dof, free_names)
    covariance = np.zeros((len(names), len(names)))
    kept = np.flatnonzero(free[: len(names)])
    covariance[np.ix_(kept, kept)] = covariance_free
    std = dict(zip(names, np.sqrt(np.diag(covariance)).tolist(), strict=True))
    return RefinedSolution(
        K=K,
        std=std,
        distortion=distortion,
        stage_to_camera=R,
        planes=planes,
        rms_px=float(np.sqrt(np.mean(result.residuals.reshape(-1, 2) ** 2) * 2)),
        frame_rms_px=frame_rms(result.residuals, layout, len(observations)),
        covariance=covariance,
        seed=Intrinsics(seed_K),
        seed_rms_px=float(np.sqrt(np.mean(seed_residuals.reshape(-1, 2) ** 2) * 2)),
        evaluations=result.evaluations,
        observation_group=layout.group,
        observation_frame=layout.frame,
        observed_px=layout.pixels,
        residual_px=result.residuals.reshape(-1, 2),
        unknowns=full(result.x),
        lens_model=layout.lens_model,
    )


def _rotation_derivative(d_point3: np.ndarray, camera_points: np.ndarray) -> np.ndarray:
    """(n, 2, 3) derivative of each pixel with respect to a small rotation of its camera."""
    # A small rotation w of the camera takes a point X to X + w x X = X - [X]x w.
    cross = np.zeros((len(camera_points), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -camera_points[:, 2], camera_points[:, 1], -camera_points[:, 0]
    cross -= cross.transpose(0, 2, 1)
    return -np.einsum("nij,njk->nik", d_point3, cross)


@dataclass(frozen=True)
class InputSensitivities:
    """The error of the refined intrinsics (fu fv skew u0 v0, then k1..p2 when estimated), to
    first order, when what the refinement took as exact is not, per unit of that input's error
    (what happened minus what the refinement was told): per group, ``move`` (M, count, 3) per
    mm of each moved frame's stage move along each stage axis, and ``rotation`` (M + 1, count,
    3) per radian of a small rotation of each frame's camera (the base frame first) about the
    camera's x, y and z axes."""

    move: list[np.ndarray]
    rotation: list[np.ndarray]


def input_sensitivities(groups: Sequence[TranslationGroup], solution: RefinedSolution, with_distortion: LensChoice) -> InputSensitivities:
    """The refinement's sensitivity to its inputs at ``solution`` (a refinement of ``groups``
    without fixed skew): (J^T J)^-1 J^T D, D the pixels' derivative with respect to the input."""
    observations = _as_observations(groups)
    layout = _Layout(observations, with_distortion)
    if len(solution.unknowns) != layout.size:
        raise ValueError("the solution is not a refinement of these groups")
    x = solution.unknowns
    _, distortion, R, _, _, _ = _unpack(x, layout)
    _, _, camera_points = _camera_points(x, layout)
    K = camera_matrix(*x[:_GLOBAL_INTRINSIC])
    d_point3, _ = _pixel_derivatives(K, distortion, camera_points, layout.lens_model)
    d_move = -np.einsum("nij,jk->nik", d_point3, R)
    d_rotation = _rotation_derivative(d_point3, camera_points)
    # One block of three input columns per (group, frame): moves for the moved frames,
    # rotations for every frame.
    frame_count = [len(g.moves_mm) + 1 for g in observations]
    frame_start = np.cumsum([0, *frame_count])[:-1]
    column_block = frame_start[layout.group] + layout.frame
    blocks = int(sum(frame_count))
    system, jacobian_blocks = _undamped_system(x, layout, len(observations))
    count = len(PARAMETER_NAMES) + layout.terms
    per_input = {}
    for name, derivative in (("move", d_move), ("rotation", d_rotation)):
        influence = system.influence(jacobian_blocks, derivative, column_block, blocks, count)
        per_input[name] = influence.reshape(count, blocks, 3).transpose(1, 0, 2)
    return InputSensitivities(
        move=[per_input["move"][start + 1 : start + frames] for start, frames in zip(frame_start, frame_count, strict=True)],
        rotation=[per_input["rotation"][start : start + frames] for start, frames in zip(frame_start, frame_count, strict=True)],
    )


@dataclass(frozen=True)
class ImpliedRotation:
    """The small camera rotation (radians, about the camera's x, y, z axes) that best explains
    one frame's reprojection residuals, and the frame's residual RMS before and after it."""

    rotation_rad: np.ndarray
    rms_px: float
    rms_after_px: float

    @property
    def angle_deg(self) -> float:
        return float(np.degrees(np.linalg.norm(self.rotation_rad)))

    @property
    def explained(self) -> float:
        """The share of the residuals' mean square the rotation accounts for."""
        return 1.0 - (self.rms_after_px / self.rms_px) ** 2 if self.rms_px > 0 else 0.0


def implied_rotation(
    solution: RefinedSolution, group: int, base_pixels: np.ndarray, moved_pixels: np.ndarray, move_mm: np.ndarray
) -> ImpliedRotation:
    """How far the camera seems to have turned in a moved frame of ``group`` (index into the
    refined groups) that the refinement did not use: where the model carries each base pixel
    by ``move_mm``, against where it was seen (``moved_pixels``, NaN where not), fitted by the
    least-squares rotation w with D w = seen - carried, D the pixels' derivative with respect
    to a small rotation of that camera. A frame the refinement used would have pulled the
    group's plane and points towards itself and hidden part of its turn."""
    seen = np.all(np.isfinite(moved_pixels), axis=1)
    points = _moved_camera_points(solution, group, np.asarray(base_pixels, float)[seen], move_mm)
    d_point3, _ = _pixel_derivatives(solution.K, np.asarray(solution.distortion, float), points, solution.lens_model)
    derivative = _rotation_derivative(d_point3, points).reshape(-1, 3)
    residual = (project(solution.K, points, solution.distortion, solution.lens_model) - np.asarray(moved_pixels, float)[seen]).ravel()
    rotation, *_ = np.linalg.lstsq(derivative, -residual, rcond=None)
    after = residual + derivative @ rotation
    return ImpliedRotation(rotation, float(np.sqrt(np.mean(residual**2) * 2)), float(np.sqrt(np.mean(after**2) * 2)))


def cramer_rao_covariance(
    groups: Sequence[TranslationGroup],
    K: np.ndarray,
    stage_to_camera: np.ndarray,
    planes: np.ndarray,
    points: Sequence[np.ndarray],
    noise_std_px: float,
    distortion: np.ndarray | None = None,
) -> np.ndarray:
    """Cramer-Rao bound on the intrinsics for the refinement's measurement model.

    Evaluated at the given (true) parameters: ``planes`` (G, 3) is n / d of each group's
    plane in its base camera frame, ``points`` per group the (N, 2) ideal normalised
    coordinates x / z of each point in the base frame; ``groups`` supply the stage moves and
    which pixels are observed (their values are not used). Independent pixel noise of
    ``noise_std_px`` per coordinate. Returns the covariance bound of fu, fv, skew, u0, v0
    (then the lens coefficients when ``distortion`` is given: 4, 5 or 8 of them), in the order
    of ``RefinedSolution``.
    """
    observations = _as_observations(groups)
    coefficients = np.zeros(0) if distortion is None else np.asarray(distortion, float).ravel()
    layout = _Layout(observations, len(coefficients))
    parts = [intrinsic_parameters(K), coefficients]
    parts += [cv2.Rodrigues(np.asarray(stage_to_camera, float))[0].ravel(), np.ravel(planes), np.concatenate(points).ravel()]
    count = len(PARAMETER_NAMES) + layout.terms
    return _undamped_system(np.concatenate(parts), layout, len(observations))[0].covariance(noise_std_px**2, count)
