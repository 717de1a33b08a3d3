"""Descriptor matching: brute force for two views, and search by projection against the map.

Hamming distances of candidate pairs are computed in numpy with a 256-entry popcount table on
XOR'd descriptors, so a projection search over a few thousand map points stays vectorized.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..descriptors import POPCOUNT, hamming, one_to_one
from ._kernels import best_two_of_neighbours

# Keypoints compared per projected map point: the nearest ten within the search radius hold
# the right one when there is one; more only add ambiguous candidates and time.
MAX_CANDIDATES = 10
NO_MATCH = 10_000  # a "best distance" larger than any Hamming distance (256 bits at most)


def match_brute_force(
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    ratio: float = 0.8,
    max_hamming: int = 64,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Mutual nearest neighbours passing Lowe's ratio test.

    Args:
        desc_a: (Na, 32) uint8 query descriptors.
        desc_b: (Nb, 32) uint8 train descriptors.
        ratio: best distance must be below ``ratio`` times the second best.
        max_hamming: largest accepted distance in bits.
        mask: optional (Na, Nb) uint8, nonzero where a pair may match (epipolar constraint).
    Returns:
        (M, 2) int64 pairs (index into a, index into b), sorted by index into a.
    """
    if len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros((0, 2), np.int64)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = (
        bf.knnMatch(desc_a, desc_b, k=2, mask=mask)
        if mask is not None
        else bf.knnMatch(desc_a, desc_b, k=2)
    )
    rows = []
    for m in knn:
        if not m:
            continue
        best = m[0]
        if best.distance > max_hamming:
            continue
        if len(m) > 1 and best.distance >= ratio * m[1].distance:
            continue
        rows.append((best.queryIdx, best.trainIdx, best.distance))
    if not rows:
        return np.zeros((0, 2), np.int64)
    arr = np.array(rows, dtype=np.float64)
    return one_to_one(arr[:, 0].astype(np.int64), arr[:, 1].astype(np.int64), arr[:, 2])


def search_by_projection(
    proj_uv: np.ndarray,
    point_desc: np.ndarray,
    radius_px: float,
    kps_uv: np.ndarray,
    kps_desc: np.ndarray,
    max_hamming: int,
    ratio: float,
    tree: cKDTree | None = None,
    max_candidates: int = MAX_CANDIDATES,
) -> np.ndarray:
    """Match projected map points to keypoints within a radius.

    Args:
        proj_uv: (P, 2) predicted pixel positions of map points (undistorted).
        point_desc: (P, 32) uint8 descriptors of those points.
        radius_px: search radius in pixels.
        kps_uv: (N, 2) undistorted keypoint positions.
        kps_desc: (N, 32) uint8 keypoint descriptors.
        max_hamming: largest accepted distance.
        ratio: best must be below ``ratio`` times the second best candidate in the radius.
        tree: a cKDTree over ``kps_uv``, when the caller already has one.
        max_candidates: only the nearest this many keypoints in the radius are compared.
    Returns:
        (M, 2) int64 pairs (point index, keypoint index), one-to-one, sorted by point index.
    """
    if len(proj_uv) == 0 or len(kps_uv) == 0:
        return np.zeros((0, 2), np.int64)
    tree = tree if tree is not None else cKDTree(kps_uv)
    radius = float(radius_px)
    # The k nearest keypoints within the radius, as fixed-size arrays (no per-point lists).
    k = min(max_candidates, len(kps_uv))
    dist, idx = tree.query(proj_uv, k=k, distance_upper_bound=radius)
    dist, idx = dist.reshape(len(proj_uv), k), idx.reshape(len(proj_uv), k)
    valid = np.isfinite(dist)
    best_k, best, second = best_two_of_neighbours(
        np.where(valid, idx, 0).astype(np.int64),
        valid,
        np.ascontiguousarray(point_desc),
        np.ascontiguousarray(kps_desc),
        POPCOUNT,
    )
    pts = np.flatnonzero((best_k >= 0) & (best <= max_hamming) & (best < ratio * second))
    return one_to_one(pts, best_k[pts], best[pts].astype(np.float64))


def match_candidates(
    ia: np.ndarray,
    ib: np.ndarray,
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    max_hamming: int,
    ratio: float,
) -> np.ndarray:
    """Best match of each a among its candidate pairs (ia[k], ib[k]), ratio-tested, one-to-one.

    Args:
        ia, ib: (C,) int64 candidate pairs (from a radius search or an epipolar band).
        desc_a, desc_b: (Na, 32), (Nb, 32) uint8 descriptors.
        max_hamming: largest accepted distance.
        ratio: best must be below ``ratio`` times the second-best candidate of the same a.
    Returns:
        (M, 2) int64 pairs (index into a, index into b), sorted by index into a.
    """
    if len(ia) == 0:
        return np.zeros((0, 2), np.int64)
    dist = hamming(desc_a[ia], desc_b[ib])
    best, second, best_k = _best_two(ia, ib, dist, len(desc_a))
    ok = (best <= max_hamming) & (best < ratio * second)
    pts = np.flatnonzero(ok)
    if len(pts) == 0:
        return np.zeros((0, 2), np.int64)
    pairs = one_to_one(pts, best_k[pts], best[pts].astype(np.float64))
    return pairs[np.argsort(pairs[:, 0], kind="stable")]


def _best_two(
    pi: np.ndarray, ki: np.ndarray, dist: np.ndarray, n_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: best distance, second-best distance (inf if none) and the best keypoint."""
    order = np.lexsort((ki, dist, pi))
    ps, ds, ks = pi[order], dist[order], ki[order]
    first = np.r_[True, ps[1:] != ps[:-1]]
    best = np.full(n_points, NO_MATCH, np.int64)
    best_k = np.full(n_points, -1, np.int64)
    best[ps[first]] = ds[first]
    best_k[ps[first]] = ks[first]
    second = np.full(n_points, np.inf)
    nxt = np.flatnonzero(first) + 1
    has_second = nxt < len(ps)
    nxt = nxt[has_second]
    same = ps[nxt] == ps[nxt - 1]
    second[ps[nxt[same]]] = ds[nxt[same]]
    return best, second, best_k
