"""Multiple-view geometry shared by every stage: poses, projection, triangulation, noise.

The only place these live: the frontend, the map and the backend all import them from here, so
a point is projected the same way (bit for bit) wherever it is projected.

Conventions: ``T_a_b`` (4, 4) maps points of frame b into frame a (``T_cam_world`` takes world
points into the camera, ``T_world_cam`` is the camera's pose); the camera looks along +z, x
right, y down; pixels are ideal (undistorted) pinhole coordinates.
"""

from __future__ import annotations

import cv2
import numpy as np

# 95 % quantiles of the chi-square distribution: the squared whitened error a correct
# measurement stays below 95 % of the time (ORB-SLAM's inlier tests).
CHI2_1DOF = 3.841  # a point-to-line distance (epipolar constraint)
CHI2_2DOF = 5.991  # a point-to-point distance (reprojection)


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """(P, 3) points of frame b -> (P, 3) the same points in frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def project(K: np.ndarray, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of camera-frame points: the one projection of the package.

    Args:
        K: (3, 3) intrinsics (no skew).
        points_cam: (P, 3) points in the camera frame, metres.

    Returns:
        (uv (P, 2) float64 pixels, depth (P,) z in metres); points at z <= 0 give inf or
        meaningless pixels: test the depth.
    """
    z = points_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * points_cam[:, 0] / z + K[0, 2]
        v = K[1, 1] * points_cam[:, 1] / z + K[1, 2]
    return np.stack([u, v], axis=1), z


def project_world(
    T_cam_world: np.ndarray, xyz: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World points (P, 3) -> (pixels (P, 2), depth (P,)) seen from camera ``T_cam_world``."""
    return project(K, transform(T_cam_world, xyz))


def orthonormalize(T: np.ndarray) -> np.ndarray:
    """The nearest rigid transform to (4, 4) ``T`` (rotation projected onto SO(3) by SVD).

    Poses are chained frame after frame (velocity times last pose); without this, round-off
    in a rotation compounds until the "rotation" visibly shrinks the scene.
    """
    U, _, Vt = np.linalg.svd(T[:3, :3])
    out = T.copy()
    out[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def so3_exp(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the rotation vector ``w`` (3,), radians (Rodrigues)."""
    R, _ = cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))
    return R


def fraction(T: np.ndarray, f: float) -> np.ndarray:
    """The rigid motion ``T`` scaled to fraction ``f`` (rotation angle and translation)."""
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    R, _ = cv2.Rodrigues(rvec * f)
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = T[:3, 3] * f
    return out


def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle of a (3, 3) rotation, degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def triangulate(P1: np.ndarray, P2: np.ndarray, uv1: np.ndarray, uv2: np.ndarray) -> np.ndarray:
    """(M, 3) points (linear, DLT) in the frame where P1 = K [R1|t1] and P2 = K [R2|t2] are
    expressed, from (M, 2) pixel pairs; non-finite where the rays are parallel."""
    X = cv2.triangulatePoints(P1, P2, uv1.T.astype(np.float64), uv2.T.astype(np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (X[:3] / X[3]).T


def fundamental_between(T_cw_a: np.ndarray, T_cw_b: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(3, 3) F with x_a^T F x_b = 0 for pixels of the same point in views a and b."""
    T_ab = T_cw_a @ np.linalg.inv(T_cw_b)
    R, t = T_ab[:3, :3], T_ab[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    K_inv = np.linalg.inv(K)
    return K_inv.T @ tx @ R @ K_inv


def level_sigma(octaves: np.ndarray, scale_factor: float) -> np.ndarray:
    """(N,) pixel standard deviation of a keypoint's position, growing with its pyramid level."""
    return np.power(scale_factor, octaves.astype(np.float64))


# ---- similarities: a rigid motion with a scale, [[s R, t], [0, 1]] (monocular maps) ----
def sim3_matrix(scale: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) ``[[s R, t], [0, 1]]`` from its parts."""
    S = np.eye(4)
    S[:3, :3] = scale * np.asarray(R, np.float64)
    S[:3, 3] = t
    return S


def sim3_parts(S: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(scale, R (3, 3), t (3,)) of a (4, 4) similarity (a rigid transform has scale 1)."""
    A = np.asarray(S, np.float64)[:3, :3]
    scale = float(np.cbrt(np.linalg.det(A)))
    return scale, A / scale, np.asarray(S, np.float64)[:3, 3].copy()


def sim3_inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) similarity: ``[[R^T / s, -R^T t / s], [0, 1]]``."""
    s, R, t = sim3_parts(S)
    return sim3_matrix(1.0 / s, R.T, -(R.T @ t) / s)
