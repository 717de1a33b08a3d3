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


@njit(cache=True, nogil=True)
def _popcount_xor(words, a, c):
    """Bits that differ between rows a and c of (N, 4) uint64 descriptors (SWAR popcount)."""
    h = 0
    for w in range(4):
        v = words[a, w] ^ words[c, w]
        v = v - ((v >> np.uint64(1)) & np.uint64(0x5555555555555555))
        v = (v & np.uint64(0x3333333333333333)) + ((v >> np.uint64(2)) & np.uint64(0x3333333333333333))
        v = (v + (v >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
        h += np.int64((v * np.uint64(0x0101010101010101)) >> np.uint64(56))
    return h


@njit(cache=True, nogil=True)
def nearest_twin(x, y, desc, radius):
    """Per keypoint, the smallest Hamming distance to another keypoint within ``radius`` px.

    The image is cut into horizontal bands ``radius`` high, each sorted by x. A keypoint is
    compared with the keypoints right of it in its own band and with those of the band below
    whose x is within ``radius``: every pair closer than ``radius`` is seen once, and the work
    grows with the keypoints in a (2 radius)^2 window, not with all pairs.

    Args:
        x, y: (N,) float64 pixel coordinates (y >= 0).
        desc: (N, 32) uint8 descriptors.
        radius: pixels, > 0.
    Returns:
        (N,) int64 distances in bits; 256 where no other keypoint is within the radius.
    """
    n = x.shape[0]
    band = np.floor(y / radius).astype(np.int64)
    order = np.argsort(band * (x.max() + 2 * radius + 1) + x)  # by band, then by x
    xs, ys, bs = x[order], y[order], band[order]
    words = np.empty((n, 4), np.uint64)  # the descriptors in that order, as 64-bit words
    for a in range(n):
        for w in range(4):
            v = np.uint64(0)
            for b in range(8):
                v |= np.uint64(desc[order[a], 8 * w + b]) << np.uint64(8 * b)
            words[a, w] = v
    n_bands = bs[-1] + 2 if n else 1
    first = np.searchsorted(bs, np.arange(n_bands + 1))  # band k is rows first[k]:first[k+1]
    near = np.full(n, 256, np.int64)
    r2 = radius * radius
    for a in range(n):
        k = bs[a]
        for c in range(a + 1, first[k + 1]):  # own band, to the right
            dx = xs[c] - xs[a]
            if dx > radius:
                break
            dy = ys[c] - ys[a]
            if dx * dx + dy * dy <= r2:
                h = _popcount_xor(words, a, c)
                near[a] = min(near[a], h)
                near[c] = min(near[c], h)
        lo, hi = first[k + 1], first[k + 2]  # the band below, x within the radius
        c = lo + np.searchsorted(xs[lo:hi], xs[a] - radius)
        while c < hi and xs[c] <= xs[a] + radius:
            dx = xs[c] - xs[a]
            dy = ys[c] - ys[a]
            if dx * dx + dy * dy <= r2:
                h = _popcount_xor(words, a, c)
                near[a] = min(near[a], h)
                near[c] = min(near[c], h)
            c += 1
    twin = np.empty(n, np.int64)
    twin[order] = near
    return twin
