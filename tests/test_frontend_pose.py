"""Motion-only refinement and PnP on synthetic 3-D to 2-D matches."""

from __future__ import annotations

import cv2
import numpy as np

from pyvslam.frontend.pose import pnp_ransac, refine_pose
from pyvslam.geometry import orthonormalize, project_world

K = np.array([[700.0, 0, 600], [0, 700.0, 185], [0, 0, 1]])


def _scene(n=300, outliers=60, seed=0):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(5, 30, n)]
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.02, -0.05, 0.01]))[0]
    T[:3, 3] = [0.2, -0.1, -1.0]
    uv, _ = project_world(T, X, K)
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


def _normal_equations_numpy(T, X, uv, inv_sigma2, K, delta):
    """The normal equations written with the (N, 2, 6) Jacobian, as the textbook does."""
    fx, fy = K[0, 0], K[1, 1]
    pc = X @ T[:3, :3].T + T[:3, 3]
    x, y, z = pc[:, 0], pc[:, 1], np.maximum(pc[:, 2], 1e-6)
    r = np.stack([fx * x / z + K[0, 2] - uv[:, 0], fy * y / z + K[1, 2] - uv[:, 1]], axis=1)
    e = np.sqrt(np.sum(r * r, axis=1) * inv_sigma2)
    w = inv_sigma2 * (np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-12)) if delta else 1.0)
    J = np.zeros((len(X), 2, 6))
    J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = -fx * x * y / z**2, fx * (1 + x * x / z**2), -fx * y / z
    J[:, 0, 3], J[:, 0, 5] = fx / z, -fx * x / z**2
    J[:, 1, 0], J[:, 1, 1], J[:, 1, 2] = -fy * (1 + y * y / z**2), fy * x * y / z**2, fy * x / z
    J[:, 1, 4], J[:, 1, 5] = fy / z, -fy * y / z**2
    Jw = J * w[:, None, None]
    return np.einsum("nki,nkj->ij", Jw, J), np.einsum("nki,nk->i", Jw, r)


def test_compiled_normal_equations_equal_the_jacobian_form():
    from pyvslam.frontend._kernels import pose_normal_equations

    X, uv, T = _scene(seed=3)
    T = T.copy()
    T[:3, 3] += [0.05, -0.02, 0.1]  # off the optimum: residuals of every size
    inv_s2 = np.random.default_rng(4).uniform(0.2, 1.0, len(X))
    for delta in (0.0, np.sqrt(5.991)):
        H, g = pose_normal_equations(
            np.ascontiguousarray(T[:3, :3]), T[:3, 3].copy(), X, uv, inv_s2,
            K[0, 0], K[1, 1], K[0, 2], K[1, 2], delta,
        )  # fmt: skip
        H_ref, g_ref = _normal_equations_numpy(T, X, uv, inv_s2, K, delta)
        np.testing.assert_allclose(H, H_ref, rtol=1e-10, atol=1e-6)
        np.testing.assert_allclose(g, g_ref, rtol=1e-10, atol=1e-6)
        assert np.allclose(H, H.T)
