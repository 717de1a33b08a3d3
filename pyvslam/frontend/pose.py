"""Pose of one camera from 3-D to 2-D matches: robust Gauss-Newton and a PnP RANSAC fallback.

The refinement is ORB-SLAM's motion-only bundle adjustment: a few rounds of Gauss-Newton with a
Huber kernel, after each of which every match is classified inlier or outlier by its chi-square
error (2 dof, 95%), so an outlier can come back if the pose moves. The normal equations are
summed point by point in a compiled loop (``_kernels.pose_normal_equations``, which also writes
out the Jacobian).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..geometry import CHI2_2DOF, orthonormalize, project_world, so3_exp
from ._kernels import pose_normal_equations

GN_DAMPING = 1e-9  # added to H's diagonal so a point set without depth spread still solves
GN_CONVERGED = 1e-7  # a step this small (radians and map units) changes no pixel: stop
MIN_POSE_POINTS = 6  # fewer leave a 6-dof pose without redundancy: no outlier can be seen
PNP_ITERATIONS = 200  # AP3P samples 3 points: 200 draws find an all-inlier one at 50 % outliers
PNP_CONFIDENCE = 0.999  # OpenCV stops early once this sure of the best sample


def _gauss_newton(
    T: np.ndarray,
    X: np.ndarray,
    uv: np.ndarray,
    inv_sigma2: np.ndarray,
    K: np.ndarray,
    huber: bool,
    iterations: int,
) -> np.ndarray:
    """Gauss-Newton on the pose alone; the normal equations are summed by a compiled loop."""
    delta = np.sqrt(CHI2_2DOF) if huber else 0.0
    X = np.ascontiguousarray(X, dtype=np.float64)
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    inv_sigma2 = np.ascontiguousarray(inv_sigma2, dtype=np.float64)
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    T = T.copy()
    for _ in range(iterations):
        H, g = pose_normal_equations(
            np.ascontiguousarray(T[:3, :3]), T[:3, 3].copy(), X, uv, inv_sigma2,
            fx, fy, cx, cy, delta,
        )  # fmt: skip
        try:
            xi = -np.linalg.solve(H + GN_DAMPING * np.eye(6), g)
        except np.linalg.LinAlgError:
            break
        dT = np.eye(4)
        dT[:3, :3] = so3_exp(xi[:3])
        dT[:3, 3] = xi[3:]
        T = dT @ T
        if np.linalg.norm(xi) < GN_CONVERGED:
            break
    return T


def refine_pose(
    T_cam_world: np.ndarray,
    X: np.ndarray,
    uv: np.ndarray,
    sigma: np.ndarray,
    K: np.ndarray,
    rounds: int = 4,
    iterations: int = 10,
) -> tuple[np.ndarray, np.ndarray]:
    """Motion-only bundle adjustment.

    Args:
        T_cam_world: (4, 4) initial guess.
        X: (M, 3) world points; uv: (M, 2) undistorted pixels; sigma: (M,) pixel std-devs.
        K: (3, 3) intrinsics.
    Returns:
        (T_cam_world (4, 4), inlier (M,) bool).
    """
    inlier = np.ones(len(X), bool)
    inv_s2 = 1.0 / sigma**2
    T = T_cam_world
    for k in range(rounds):
        if inlier.sum() < MIN_POSE_POINTS:
            break
        T = _gauss_newton(
            T, X[inlier], uv[inlier], inv_s2[inlier], K, huber=k < rounds - 1, iterations=iterations
        )
        p, z = project_world(T, X, K)
        chi2 = np.sum((p - uv) ** 2, axis=1) * inv_s2
        inlier = (z > 0) & (chi2 < CHI2_2DOF)
        inlier &= np.isfinite(chi2)
    return orthonormalize(T), inlier


def pnp_ransac(
    X: np.ndarray,
    uv: np.ndarray,
    K: np.ndarray,
    threshold_px: float,
    seed: int,
    iterations: int = PNP_ITERATIONS,
) -> tuple[np.ndarray | None, np.ndarray]:
    """Pose from scratch with RANSAC (AP3P). Returns (T_cam_world or None, inlier (M,) bool)."""
    inlier = np.zeros(len(X), bool)
    if len(X) < MIN_POSE_POINTS:
        return None, inlier
    order = ransac_order(len(X), seed)
    ok, rvec, tvec, idx = cv2.solvePnPRansac(
        X[order].astype(np.float64),
        uv[order].astype(np.float64),
        K,
        None,
        iterationsCount=iterations,
        reprojectionError=threshold_px,
        confidence=PNP_CONFIDENCE,
        flags=cv2.SOLVEPNP_AP3P,
    )
    if not ok or idx is None:
        return None, inlier
    T = np.eye(4)
    T[:3, :3] = so3_exp(rvec.ravel())
    T[:3, 3] = tvec.ravel()
    inlier[order[idx.ravel()]] = True
    return T, inlier


def ransac_order(n: int, seed: int) -> np.ndarray:
    """The order in which ``n`` correspondences are handed to an OpenCV RANSAC.

    OpenCV's RANSAC draws its minimal samples from an internal generator with a fixed state
    (``cv2.setRNGSeed`` does not reach it), so a run's seed can only change which samples are
    tried through the order of the input. Seed 0 keeps the natural order; any other seed gives
    a fixed permutation. Either way the same seed gives the same result, bit for bit.
    """
    if seed == 0:
        return np.arange(n)
    return np.random.default_rng(seed).permutation(n)
