"""Two-view geometry: the normalised 8-point fundamental matrix, the pose from an essential
matrix with cheirality, and linear triangulation. Convention: a point X in the left camera's
frame is ``R @ X + T`` in the right camera's frame; F satisfies m_r^T F m_l = 0."""

from __future__ import annotations

import cv2
import numpy as np

from calib.errors import CalibrationError


def fundamental_matrix(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Normalised 8-point F with m_r^T F m_l = 0, from (N >= 8, 2) correspondences."""
    left = np.ascontiguousarray(left, np.float64).reshape(-1, 2)
    right = np.ascontiguousarray(right, np.float64).reshape(-1, 2)
    if len(left) < 8:
        raise CalibrationError(f"the fundamental matrix needs at least 8 correspondences, got {len(left)}")
    F, _ = cv2.findFundamentalMat(left, right, cv2.FM_8POINT)
    if F is None or F.shape != (3, 3):
        raise CalibrationError("the correspondences do not determine a fundamental matrix (degenerate wand motion?)")
    return F / np.linalg.norm(F)


def skew_matrix(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def triangulate(K_left: np.ndarray, K_right: np.ndarray, R: np.ndarray, T: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(N, 3) points in the left camera's frame from (N, 2) pixels (linear, cv2)."""
    P_left = K_left @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P_right = K_right @ np.hstack([R, np.asarray(T, float).reshape(3, 1)])
    homogeneous = cv2.triangulatePoints(P_left, P_right, np.asarray(left, float).T, np.asarray(right, float).T)
    return (homogeneous[:3] / homogeneous[3]).T


def pose_from_essential(
    E: np.ndarray, K_left: np.ndarray, K_right: np.ndarray, left: np.ndarray, right: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) with |T| = 1 from E by SVD (equation (11)): of the four candidates, the one
    that puts the most triangulated points in front of both cameras (cheirality)."""
    U, _, Vt = np.linalg.svd(E)
    if np.linalg.det(U) < 0:
        U = -U
    if np.linalg.det(Vt) < 0:
        Vt = -Vt
    Z = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    best: tuple[np.ndarray, np.ndarray] = (U @ Z @ Vt, U[:, 2])
    best_count = -1
    # A spread sample of points decides the sign ambiguity as well as all of them would.
    sample = np.linspace(0, len(left) - 1, min(len(left), 24)).astype(int)
    left, right = np.asarray(left)[sample], np.asarray(right)[sample]
    for R in (U @ Z @ Vt, U @ Z.T @ Vt):
        for T in (U[:, 2], -U[:, 2]):
            points = triangulate(K_left, K_right, R, T, left, right)
            in_front = np.sum((points[:, 2] > 0) & ((points @ R.T + T)[:, 2] > 0))
            if in_front > best_count:
                best, best_count = (R, T), in_front
    return best
