"""Binary descriptors (ORB's 256 bits as (N, 32) uint8): Hamming distances and one-to-one pairs.

Used by the frontend's matching and by the map's triangulation alike, so it sits below both.
"""

from __future__ import annotations

import numpy as np

POPCOUNT = np.array([(i).bit_count() for i in range(256)], dtype=np.uint8)  # bits set per byte


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of (N, 32) uint8 descriptors -> (N,) int32 bits."""
    return POPCOUNT[np.bitwise_xor(a, b)].sum(axis=1, dtype=np.int32)


def one_to_one(ia: np.ndarray, ib: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Keep, for each b, only its closest a (ties: lowest a), so no keypoint is used twice.

    Args:
        ia, ib: (M,) int64 candidate pairs; dist: (M,) their distances.
    Returns:
        (K, 2) int64 pairs, sorted by ia.
    """
    if len(ia) == 0:
        return np.zeros((0, 2), np.int64)
    order = np.lexsort((ia, dist, ib))
    ib_sorted = ib[order]
    first = np.r_[True, ib_sorted[1:] != ib_sorted[:-1]]
    keep = order[first]
    keep = keep[np.argsort(ia[keep], kind="stable")]
    return np.stack([ia[keep], ib[keep]], axis=1)
