"""Compiled inner loop of epipolar matching (numba, one core).

For every keypoint of the new keyframe, scan the partner's free keypoints, keep those whose
epipolar line passes within the chi-square band and whose pyramid level is within one, and
return the best and second-best Hamming distance. The numpy version of this builds several
(Na, Nb) arrays per keyframe pair and was the slowest stage of the pipeline.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..descriptors import POPCOUNT


@njit(cache=True, nogil=True)
def epipolar_best_two(uv_a, lines_b, band2_a, oct_a, oct_b, desc_a, desc_b, popcount):
    """Best two candidates in the epipolar band, per keypoint of a.

    Args:
        uv_a: (Na, 2) float64 pixels in image a.
        lines_b: (Nb, 3) float64 epipolar lines in image a of b's keypoints, normalized so
            that (l0, l1) has unit length (then l . (u, v, 1) is a distance in pixels).
        band2_a: (Na,) float64 squared band half-width per keypoint of a.
        oct_a, oct_b: (Na,), (Nb,) int32 pyramid levels.
        desc_a, desc_b: (Na, 32), (Nb, 32) uint8 descriptors.
        popcount: (256,) uint8 bit counts.
    Returns:
        (best_b (Na,) int64 (-1: none), best (Na,) int64, second (Na,) int64) distances.
    """
    na, nb = uv_a.shape[0], lines_b.shape[0]
    best_b = np.full(na, -1, np.int64)
    best = np.full(na, 1 << 20, np.int64)
    second = np.full(na, 1 << 20, np.int64)
    for i in range(na):
        u, v = uv_a[i, 0], uv_a[i, 1]
        for j in range(nb):
            if abs(oct_a[i] - oct_b[j]) > 1:
                continue
            d = lines_b[j, 0] * u + lines_b[j, 1] * v + lines_b[j, 2]
            if d * d >= band2_a[i]:
                continue
            h = 0
            for k in range(32):
                h += popcount[desc_a[i, k] ^ desc_b[j, k]]
            if h < best[i]:
                second[i] = best[i]
                best[i] = h
                best_b[i] = j
            elif h < second[i]:
                second[i] = h
    return best_b, best, second


def epipolar_candidates(
    uv_a: np.ndarray,
    uv_b: np.ndarray,
    F: np.ndarray,
    band2_a: np.ndarray,
    oct_a: np.ndarray,
    oct_b: np.ndarray,
    desc_a: np.ndarray,
    desc_b: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Numpy-facing wrapper of :func:`epipolar_best_two`; F maps b's pixels to lines in a."""
    lines = np.c_[uv_b, np.ones(len(uv_b))] @ F.T
    lines /= np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)[:, None]
    return epipolar_best_two(
        np.ascontiguousarray(uv_a, np.float64),
        np.ascontiguousarray(lines),
        band2_a.astype(np.float64),
        oct_a.astype(np.int32),
        oct_b.astype(np.int32),
        np.ascontiguousarray(desc_a),
        np.ascontiguousarray(desc_b),
        POPCOUNT,
    )
