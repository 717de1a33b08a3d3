"""Motion-only refinement and PnP on synthetic 3-D to 2-D matches."""

from __future__ import annotations

import cv2
import numpy as np

from pyvslam.frontend.pose import orthonormalize, pnp_ransac, project, refine_pose

K = np.array([[700.0, 0, 600], [0, 700.0, 185], [0, 0, 1]])


def _scene(n=300, outliers=60, seed=0):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(5, 30, n)]
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.02, -0.05, 0.01]))[0]
    T[:3, 3] = [0.2, -0.1, -1.0]
    uv, _ = project(T, X, K)
    uv += rng.normal(0, 0.5, uv.shape)
    uv[:outliers] += rng.uniform(20, 60, (outliers, 2)) * rng.choice([-1, 1], (outliers, 2))
    return X, uv, T


def test_refine_pose_recovers_pose_and_flags_outliers():
    X, uv, T_true = _scene()
    T0 = T_true.copy()
    T0[:3, 3] += [0.1, 0.05, 0.2]
    T, inl = refine_pose(T0, X, uv, np.ones(len(X)), K)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.02
    assert not inl[:60].any()
    assert inl[60:].mean() > 0.9
    assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-12


def test_pnp_ransac_from_scratch():
    X, uv, T_true = _scene()
    T, inl = pnp_ransac(X, uv, K, threshold_px=3.0, seed=0)
    assert T is not None
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.1
    assert inl[60:].mean() > 0.8 and inl[:60].mean() < 0.1


def test_orthonormalize_projects_onto_rotations():
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, 0.1, -0.2]))[0] * 0.98
    R = orthonormalize(T)[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1) < 1e-12
