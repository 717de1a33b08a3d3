"""Compiled inner loops of the vocabulary (numba, one core).

Both loops are Hamming distances between 256-bit ORB descriptors and a handful of cluster
centres. A descriptor is read as four 64-bit words and each word's bits are counted with the
SWAR bit trick (:func:`popcount64`): the transform of an image has to fit in a few
milliseconds, and the same descent with 32 lookups in a 256-entry popcount table per distance
takes twice as long as the whole transform (``benchmarks/bench_vocabulary.py``). In numpy each
level would build an (N, k, 32) array instead.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_M1 = np.uint64(0x5555555555555555)
_M2 = np.uint64(0x3333333333333333)
_M4 = np.uint64(0x0F0F0F0F0F0F0F0F)
_H01 = np.uint64(0x0101010101010101)


@njit(cache=True, nogil=True, inline="always")
def popcount64(x):
    """Set bits of a uint64: pairs, nibbles, bytes summed in place, then all bytes by a multiply."""
    x = x - ((x >> np.uint64(1)) & _M1)
    x = (x & _M2) + ((x >> np.uint64(2)) & _M2)
    x = (x + (x >> np.uint64(4))) & _M4
    return (x * _H01) >> np.uint64(56)


@njit(cache=True, nogil=True, inline="always")
def _hamming(a, i, b, j):
    """Hamming distance between row i of a and row j of b, both (., 4) uint64."""
    h = 0
    for w in range(4):
        h += popcount64(a[i, w] ^ b[j, w])
    return h


@njit(cache=True, nogil=True)
def descend_tree(desc, centres, first_child, n_children, direct_level):
    """Walk each descriptor from the root to a leaf, always into the nearest child.

    Ties go to the child stored first, so the walk is deterministic.

    Args:
        desc: (N, 4) uint64 descriptors (the (N, 32) uint8 rows viewed as 64-bit words).
        centres: (M, 4) uint64 node centres (row 0, the root, is unused).
        first_child: (M,) int32 index of a node's first child; n_children: (M,) int32.
        direct_level: tree level (root 0) whose node is also reported per descriptor.
    Returns:
        (leaf (N,) int32, node_at_level (N,) int32): the leaf reached, and the node passed at
        ``direct_level`` (the leaf itself when the leaf lies above that level).
    """
    n = desc.shape[0]
    leaf = np.empty(n, np.int32)
    at_level = np.empty(n, np.int32)
    for i in range(n):
        node = 0
        level = 0
        chosen = 0
        while n_children[node] > 0:
            best = 1 << 30
            best_c = -1
            c0 = first_child[node]
            for c in range(c0, c0 + n_children[node]):
                h = _hamming(desc, i, centres, c)
                if h < best:
                    best = h
                    best_c = c
            node = best_c
            level += 1
            if level <= direct_level:
                chosen = node
        leaf[i] = node
        at_level[i] = chosen
    return leaf, at_level


@njit(cache=True, nogil=True)
def nearest_centre(desc, centres):
    """Index of the nearest centre (first on ties) and its Hamming distance, per descriptor.

    Args:
        desc: (N, 4) uint64; centres: (k, 4) uint64 (32-byte descriptors as 64-bit words).
    Returns:
        (label (N,) int64, distance (N,) int64).
    """
    n = desc.shape[0]
    k = centres.shape[0]
    label = np.empty(n, np.int64)
    dist = np.empty(n, np.int64)
    for i in range(n):
        best = 1 << 30
        best_c = 0
        for c in range(k):
            h = _hamming(desc, i, centres, c)
            if h < best:
                best = h
                best_c = c
        label[i] = best_c
        dist[i] = best
    return label, dist


@njit(cache=True, nogil=True)
def majority_centres(desc, label, k):
    """Bitwise majority vote of each cluster's descriptors: the k-majority centre update.

    A bit is set when at least half of the cluster's descriptors (rounded up) set it, as
    DBoW2's ``meanValue`` for binary descriptors.

    Args:
        desc: (N, 32) uint8; label: (N,) int64 in [0, k); k: number of clusters.
    Returns:
        (centres (k, 32) uint8, size (k,) int64 descriptors per cluster).
    """
    counts = np.zeros((k, 256), np.int64)
    size = np.zeros(k, np.int64)
    for i in range(desc.shape[0]):
        c = label[i]
        size[c] += 1
        for b in range(32):
            v = desc[i, b]
            for bit in range(8):
                # np.unpackbits order: the most significant bit of a byte comes first
                counts[c, 8 * b + bit] += (v >> (7 - bit)) & 1
    centres = np.zeros((k, 32), np.uint8)
    for c in range(k):
        half = (size[c] + 1) // 2
        for b in range(32):
            v = 0
            for bit in range(8):
                if size[c] > 0 and counts[c, 8 * b + bit] >= half:
                    v |= 1 << (7 - bit)
            centres[c, b] = v
    return centres, size


@njit(cache=True, nogil=True)
def kmeanspp_seeds(desc, first, uniforms):
    """k-means++ seeding: each next seed drawn with probability proportional to D(x)^2.

    The draws are given (``uniforms``, from the caller's seeded generator), so the seeds
    depend on the seed alone. Fewer seeds come back when every remaining descriptor equals
    one already chosen.

    Args:
        desc: (N, 4) uint64 descriptors; first: row of the first seed.
        uniforms: (k - 1,) float64 in [0, 1), one per further seed.
    Returns:
        (S,) int64 rows of the seeds, S <= k.
    """
    n = desc.shape[0]
    chosen = np.empty(len(uniforms) + 1, np.int64)
    chosen[0] = first
    d2 = np.empty(n, np.float64)
    for i in range(n):
        h = _hamming(desc, i, desc, first)
        d2[i] = h * h
    count = 1
    for u in uniforms:
        total = d2.sum()
        if total <= 0.0:
            break
        target = u * total
        acc = 0.0
        nxt = n - 1
        for i in range(n):
            acc += d2[i]
            if acc > target:
                nxt = i
                break
        chosen[count] = nxt
        count += 1
        for i in range(n):
            h = _hamming(desc, i, desc, nxt)
            d2[i] = min(d2[i], h * h)
    return chosen[:count]
