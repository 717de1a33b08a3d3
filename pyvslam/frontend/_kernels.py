"""Compiled inner loop of the projection search (numba, one core).

Per map point, compare its descriptor with its k nearest keypoints inside the radius and keep
the best and second-best Hamming distances: a loop of a few thousand points times k, which in
numpy needed a sort of every candidate pair.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def best_two_of_neighbours(idx, valid, point_desc, kps_desc, popcount):
    """Best two keypoints per point among its candidates.

    Args:
        idx: (P, k) int64 candidate keypoint indices.
        valid: (P, k) bool, the candidate lies inside the radius.
        point_desc: (P, 32) uint8; kps_desc: (N, 32) uint8.
        popcount: (256,) uint8 bit counts.
    Returns:
        (best_k (P,) int64 (-1: none), best (P,) int64, second (P,) int64) distances.
    """
    p, k = idx.shape
    best_k = np.full(p, -1, np.int64)
    best = np.full(p, 1 << 20, np.int64)
    second = np.full(p, 1 << 20, np.int64)
    for i in range(p):
        for c in range(k):
            if not valid[i, c]:
                continue
            j = idx[i, c]
            h = 0
            for b in range(32):
                h += popcount[point_desc[i, b] ^ kps_desc[j, b]]
            if h < best[i] or (h == best[i] and j < best_k[i]):
                if best_k[i] >= 0:
                    second[i] = best[i]
                best[i] = h
                best_k[i] = j
            elif h < second[i]:
                second[i] = h
    return best_k, best, second


@njit(cache=True, nogil=True)
def pose_normal_equations(R, t, X, uv, inv_sigma2, fx, fy, cx, cy, huber_delta):
    """Gauss-Newton normal equations of the reprojection error for one camera pose.

    For each point: residual r = project(R X + t) - uv (2,), Jacobian J (2, 6) for a left
    perturbation xi = (omega, v) of the pose (d p = -[p]x omega + v), weight
    w = inv_sigma2 * Huber(e) with e = |r| sqrt(inv_sigma2) (no kernel when huber_delta <= 0).
    Sums H = sum w J^T J and g = sum w J^T r point by point, without the (N, 2, 6) array.

    Returns:
        (H (6, 6), g (6,)) float64.
    """
    H = np.zeros((6, 6))
    g = np.zeros(6)
    ja = np.zeros(6)
    jb = np.zeros(6)
    for i in range(X.shape[0]):
        x = R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + t[0]
        y = R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + t[1]
        z = max(R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + t[2], 1e-6)
        iz = 1.0 / z
        iz2 = 1.0 / (z * z)
        ra = fx * x / z + cx - uv[i, 0]
        rb = fy * y / z + cy - uv[i, 1]
        w = inv_sigma2[i]
        if huber_delta > 0.0:
            e = np.sqrt((ra * ra + rb * rb) * inv_sigma2[i])
            if e > huber_delta:
                w *= huber_delta / max(e, 1e-12)
        ja[0] = -fx * x * y * iz2
        ja[1] = fx * (1 + x * x * iz2)
        ja[2] = -fx * y * iz
        ja[3] = fx * iz
        ja[4] = 0.0
        ja[5] = -fx * x * iz2
        jb[0] = -fy * (1 + y * y * iz2)
        jb[1] = fy * x * y * iz2
        jb[2] = fy * x * iz
        jb[3] = 0.0
        jb[4] = fy * iz
        jb[5] = -fy * y * iz2
        for a in range(6):
            g[a] += w * (ja[a] * ra + jb[a] * rb)
            for b in range(a, 6):
                H[a, b] += w * (ja[a] * ja[b] + jb[a] * jb[b])
    for a in range(6):
        for b in range(a):
            H[a, b] = H[b, a]
    return H, g
