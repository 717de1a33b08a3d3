"""Projection search and brute-force matching on synthetic descriptors."""

from __future__ import annotations

import numpy as np

from pyvslam.frontend.matching import hamming, match_brute_force, search_by_projection


def _flip_bits(desc: np.ndarray, n_bits: int, rng) -> np.ndarray:
    out = desc.copy()
    for row in out:
        for b in rng.choice(256, n_bits, replace=False):
            row[b // 8] ^= np.uint8(1 << (b % 8))
    return out


def test_hamming_counts_bits():
    a = np.zeros((2, 32), np.uint8)
    b = a.copy()
    b[0, 0], b[1, :] = 0b1011, 255
    assert hamming(a, b).tolist() == [3, 256]


def test_projection_search_recovers_true_pairs():
    rng = np.random.default_rng(0)
    n = 300
    kps_uv = rng.uniform(0, 640, (n, 2))
    kps_desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    perm = rng.permutation(n)[:200]  # map point i is keypoint perm[i]
    pdesc = _flip_bits(kps_desc[perm], 10, rng)
    proj = kps_uv[perm] + rng.normal(0, 3, (200, 2))
    pairs = search_by_projection(proj, pdesc, 15.0, kps_uv, kps_desc, max_hamming=64, ratio=0.9)
    assert len(pairs) >= 190
    assert np.all(perm[pairs[:, 0]] == pairs[:, 1])
    assert len(np.unique(pairs[:, 1])) == len(pairs)


def test_projection_search_respects_the_radius():
    kps_uv = np.array([[100.0, 100.0]])
    desc = np.zeros((1, 32), np.uint8)
    far = search_by_projection(np.array([[130.0, 100.0]]), desc, 15.0, kps_uv, desc, 64, 0.9)
    near = search_by_projection(np.array([[110.0, 100.0]]), desc, 15.0, kps_uv, desc, 64, 0.9)
    assert len(far) == 0 and near.tolist() == [[0, 0]]


def test_projection_search_is_one_to_one():
    # Two map points project onto the same keypoint: only the closer descriptor wins it.
    kps_uv = np.array([[50.0, 50.0]])
    kdesc = np.zeros((1, 32), np.uint8)
    pdesc = np.zeros((2, 32), np.uint8)
    pdesc[0, :2] = 255  # 16 bits away
    pdesc[1, 0] = 1  # 1 bit away
    pairs = search_by_projection(
        np.array([[50.0, 50.0], [51.0, 50.0]]), pdesc, 5.0, kps_uv, kdesc, 64, 0.9
    )
    assert pairs.tolist() == [[1, 0]]


def test_brute_force_ratio_rejects_ambiguous():
    rng = np.random.default_rng(2)
    a = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    b = np.r_[_flip_bits(a, 5, rng), a[:10]]  # the first 10 have two near-identical partners
    b[50:] = _flip_bits(a[:10], 5, rng)
    pairs = match_brute_force(a, b, ratio=0.8, max_hamming=64)
    assert set(pairs[:, 0].tolist()) == set(range(10, 50))
    assert np.all(pairs[:, 1] == pairs[:, 0])
