"""Bundle adjustment of a two-camera rig on wand observations, with the bar length as a
constraint (beyond paper 002, which stops at its evolution strategy).

Unknowns: per camera fu, fv, u0, v0 (and k1, k2 when asked), the pose of the right camera
in the left one's frame (rotation vector, T), the fraction of the bar at which marker B
sits, and per frame the wand's pose: marker A's position and the bar's direction (two
angles). Markers B and C follow from the known |AC|, which fixes the metric scale. Residuals
are the reprojection errors of every seen marker in both views; ``least_squares`` with a
sparse Jacobian pattern does the rest, started from the evolution strategy's solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.sparse
from scipy.optimize import least_squares

from calib.camera import project
from calib.errors import CalibrationError
from calib.geometry.two_view import triangulate
from calib.wand.closed_form import WandSolution

CAMERA_NAMES = ("fu", "fv", "u0", "v0")
DISTORTION_NAMES = ("k1", "k2")


@dataclass(frozen=True)
class WandAdjustment:
    K_left: np.ndarray
    K_right: np.ndarray
    distortion_left: np.ndarray
    distortion_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    b_fraction: float
    std: dict[str, float]
    rms_px: float
    residuals_px: np.ndarray
    parameter_names: tuple[str, ...] = ()
    covariance: np.ndarray | None = None  # of ``parameter_names``, in that order
    # Per row of ``residuals_px`` (model - observed): the camera (0 left, 1 right) and the observed pixel.
    residual_camera: np.ndarray = field(default_factory=lambda: np.empty(0, int))
    observed_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))


def _direction(angles: np.ndarray) -> np.ndarray:
    theta, phi = angles[..., 0], angles[..., 1]
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def _project(points: np.ndarray, camera: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    fu, fv, u0, v0 = camera
    K = np.array([[fu, 0.0, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])
    return project(K, points, distortion)


class _Model:
    def __init__(self, left: np.ndarray, right: np.ndarray, bar_length_mm: float, with_distortion: bool) -> None:
        self.left, self.right = left, right
        self.bar = bar_length_mm
        self.with_distortion = with_distortion
        self.per_camera = 4 + (2 if with_distortion else 0)
        self.globals = 2 * self.per_camera + 6 + 1
        self.frames = len(left)
        self.seen_left = np.isfinite(left).all(axis=2)
        self.seen_right = np.isfinite(right).all(axis=2)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
        c = self.per_camera
        left_cam, right_cam = x[:c], x[c : 2 * c]
        dist_left = left_cam[4:6] if self.with_distortion else np.zeros(2)
        dist_right = right_cam[4:6] if self.with_distortion else np.zeros(2)
        rotvec, T, fraction = x[2 * c : 2 * c + 3], x[2 * c + 3 : 2 * c + 6], x[2 * c + 6]
        poses = x[self.globals :].reshape(-1, 5)
        return left_cam[:4], right_cam[:4], dist_left, dist_right, rotvec, T, float(fraction), poses

    def markers(self, x: np.ndarray) -> np.ndarray:
        *_, fraction, poses = self.unpack(x)
        A = poses[:, :3]
        d = _direction(poses[:, 3:])
        offsets = np.array([0.0, fraction, 1.0]) * self.bar
        return A[:, None, :] + offsets[None, :, None] * d[:, None, :]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        left_cam, right_cam, dist_left, dist_right, rotvec, T, _, _ = self.unpack(x)
        points = self.markers(x)
        R, _ = cv2.Rodrigues(rotvec)
        in_right = points @ R.T + T
        res_left = np.where(self.seen_left[..., None], _project(points, left_cam, dist_left) - np.nan_to_num(self.left), 0.0)
        res_right = np.where(self.seen_right[..., None], _project(in_right, right_cam, dist_right) - np.nan_to_num(self.right), 0.0)
        return np.concatenate([res_left.reshape(-1), res_right.reshape(-1)])

    def sparsity(self) -> scipy.sparse.csr_matrix:
        rows_per_view = self.frames * 3 * 2
        pattern = scipy.sparse.lil_matrix((2 * rows_per_view, self.globals + 5 * self.frames), dtype=np.int8)
        for view in range(2):
            offset = view * rows_per_view
            for frame in range(self.frames):
                rows = slice(offset + frame * 6, offset + frame * 6 + 6)
                pattern[rows, : self.globals] = 1
                pattern[rows, self.globals + 5 * frame : self.globals + 5 * frame + 5] = 1
        return pattern.tocsr()


def both_ends_seen(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(N,) the frames that see markers A and C in both views: the ones triangulation and the
    adjustment can use."""
    return np.isfinite(left[:, [0, 2]]).all(axis=(1, 2)) & np.isfinite(right[:, [0, 2]]).all(axis=(1, 2))


def _angles(direction: np.ndarray) -> np.ndarray:
    d = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return np.column_stack([np.arccos(np.clip(d[:, 2], -1, 1)), np.arctan2(d[:, 1], d[:, 0])])


def adjust(
    left: np.ndarray,
    right: np.ndarray,
    bar_length_mm: float,
    seed: WandSolution,
    with_distortion: bool = False,
    b_fraction: float | None = None,
) -> WandAdjustment:
    """Refine the rig from ``seed`` on (N, 3, 2) labelled views (NaN where a marker is unseen;
    frames need A and C in both views to be seeded)."""
    left, right = np.asarray(left, float), np.asarray(right, float)
    usable = both_ends_seen(left, right)
    if usable.sum() < 10:
        raise CalibrationError(f"only {int(usable.sum())} frames see both ends of the wand in both cameras; at least 10 are needed")
    left, right = left[usable], right[usable]
    A = triangulate(seed.K_left, seed.K_right, seed.R, seed.T, left[:, 0], right[:, 0])
    C = triangulate(seed.K_left, seed.K_right, seed.R, seed.T, left[:, 2], right[:, 2])
    if b_fraction is None:
        B = triangulate(seed.K_left, seed.K_right, seed.R, seed.T, np.nan_to_num(left[:, 1]), np.nan_to_num(right[:, 1]))
        seen_b = np.isfinite(left[:, 1]).all(axis=1) & np.isfinite(right[:, 1]).all(axis=1)
        b_fraction = (
            float(np.median(np.linalg.norm(B - A, axis=1)[seen_b] / np.linalg.norm(C - A, axis=1)[seen_b])) if seen_b.any() else 2.0 / 3.0
        )

    def camera(K: np.ndarray) -> list[float]:
        return [K[0, 0], K[1, 1], K[0, 2], K[1, 2]] + ([0.0, 0.0] if with_distortion else [])

    poses = np.column_stack([A, _angles(C - A)])
    x0 = np.concatenate([camera(seed.K_left), camera(seed.K_right), cv2.Rodrigues(seed.R)[0].ravel(), seed.T, [b_fraction], poses.ravel()])
    model = _Model(left, right, bar_length_mm, with_distortion)
    result = least_squares(
        model.residuals,
        x0,
        jac_sparsity=model.sparsity(),
        x_scale="jac",
        method="trf",
        xtol=1e-12,
        ftol=1e-12,
        tr_options={"atol": 1e-12, "btol": 1e-12},
    )
    left_cam, right_cam, dist_left, dist_right, rotvec, T, fraction, _ = model.unpack(result.x)
    R, _ = cv2.Rodrigues(rotvec)
    seen = np.concatenate([np.repeat(model.seen_left.reshape(-1), 2), np.repeat(model.seen_right.reshape(-1), 2)])
    residuals = result.fun[seen]
    dof = max(len(residuals) - len(result.x), 1)
    variance = float(residuals @ residuals) / dof
    J = result.jac.toarray() if scipy.sparse.issparse(result.jac) else result.jac
    names = [f"left.{n}" for n in CAMERA_NAMES + (DISTORTION_NAMES if with_distortion else ())]
    names += [f"right.{n}" for n in CAMERA_NAMES + (DISTORTION_NAMES if with_distortion else ())]
    names += ["rx", "ry", "rz", "tx", "ty", "tz", "b_fraction"]
    try:
        covariance = variance * np.linalg.inv(J.T @ J)[: model.globals, : model.globals]
    except np.linalg.LinAlgError as error:
        raise CalibrationError("the wand motion does not fix every parameter (degenerate motion)") from error
    std = dict(zip(names, np.sqrt(np.abs(np.diag(covariance))).tolist(), strict=True))

    def K(cam: np.ndarray) -> np.ndarray:
        return np.array([[cam[0], 0.0, cam[2]], [0.0, cam[1], cam[3]], [0.0, 0.0, 1.0]])

    return WandAdjustment(
        K(left_cam),
        K(right_cam),
        dist_left,
        dist_right,
        R,
        T,
        float(fraction),
        std,
        float(np.sqrt(np.mean(residuals.reshape(-1, 2) ** 2) * 2)),
        residuals.reshape(-1, 2),
        tuple(names),
        covariance,
        np.concatenate([np.zeros(int(model.seen_left.sum()), int), np.ones(int(model.seen_right.sum()), int)]),
        np.concatenate([left[model.seen_left], right[model.seen_right]]),
    )
