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
