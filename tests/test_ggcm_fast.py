"""The compiled kernel and the numpy batch give exactly the reference's counts."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semantic_filter import extract_patches, ggcm_e, ggcm_e_at


def mixed_patches(count: int, n: int, seed: int) -> np.ndarray:
    """Patches of many kinds: noise of any contrast, blurred noise, ramps, few gray levels
    (which put f / f_max * (L-1) + 1 exactly on .5, where rounding to even matters), and flat
    patches with a noisy rectangle (any number of textured regions)."""
    rng = np.random.default_rng(seed)
    out = np.empty((count, n, n), dtype=np.uint8)
    for i in range(count):
        kind = i % 6
        if kind == 0:
            lo, hi = sorted(rng.integers(0, 256, 2))
            p = rng.integers(lo, hi + 1, (n, n))
        elif kind == 1:
            p = cv2.GaussianBlur(
                rng.integers(0, 256, (n, n)).astype(np.uint8), (0, 0), rng.uniform(0.5, 4)
            )
        elif kind == 2:
            p = np.add.outer(np.arange(n) * rng.integers(0, 8), np.arange(n) * rng.integers(0, 8))
        elif kind == 3:
            p = rng.choice(np.array([0, 1, 2, 3, 4, 5, 30, 60]), (n, n))
        elif kind == 4:
            p = rng.integers(0, 3, (n, n)) * rng.integers(1, 120)
        else:  # flat with a noisy rectangle: any number of textured regions
            p = np.full((n, n), rng.integers(0, 256))
            r, c = rng.integers(0, n, 2)
            h, w = rng.integers(1, n + 1, 2)
            p[r : r + h, c : c + w] = rng.integers(0, 256, p[r : r + h, c : c + w].shape)
        out[i] = np.clip(p, 0, 255)
    return out


@pytest.mark.parametrize(
    "l, n, th",
    [
        (16, 33, 0.25),
        (9, 33, 0.2),
        (25, 31, 0.3),  # more than 16 levels: F counted in an array
        (16, 20, 0.25),
        (16, 9, 0.5),
        (9, 50, 0.25),  # region rows of 17 pixels: F counted in an array, 32-bit joint counts
        (16, 64, 0.25),  # rows of exactly 16 pixels, one past the packed counters' limit
        (16, 60, 0.25),  # rows of exactly 15 pixels, the packed counters' limit
    ],
)
def test_fast_and_numpy_equal_reference_on_random_patches(l, n, th):
    patches = mixed_patches(400, n, seed=l + n)
    ref = ggcm_e(patches, l=l, th=th, method="reference")
    assert np.array_equal(ggcm_e(patches, l=l, th=th, method="fast"), ref)
    assert np.array_equal(ggcm_e(patches, l=l, th=th, method="numpy"), ref)
    assert len(np.unique(ref)) >= 5  # the sample spans many counts, not only 0 and l


def test_fast_equals_numpy_on_many_patches():
    patches = mixed_patches(20000, 33, seed=7)
    fast = ggcm_e(patches, method="fast")
    assert np.array_equal(fast, ggcm_e(patches, method="numpy"))
    assert set(np.unique(fast)) == set(range(17))  # every count 0..16 occurs


def test_fast_equals_reference_on_real_frames(shared_data):
    images = [
        shared_data / "KITTI/sequences/07/image_0/000000.png",
        shared_data / "KITTI/sequences/06/image_0/000010.png",
    ]
    tum = sorted(
        (shared_data / "TUM/rgbd_dataset_freiburg3_long_office_household_sparse/rgb").glob("*.png")
    )
    images.append(tum[0])
    orb = cv2.ORB_create(2000)
    for path in images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        pts = np.float32([k.pt for k in orb.detect(img, None)])
        patches = extract_patches(img, pts)
        at = ggcm_e_at(img, pts)
        assert np.array_equal(at, ggcm_e(patches, method="numpy")), path
        assert np.array_equal(at[:300], ggcm_e(patches[:300], method="reference")), path


def test_energy_limit_is_the_reference_comparison():
    """``total < energy_limit(N, th)`` decides exactly as ``total / N**2 < th`` for every total,
    including thresholds that are a ratio t / N**2 exactly or one float step from it."""
    from semantic_filter._kernels import energy_limit

    rng = np.random.default_rng(3)
    checked = 0
    for n_pix in range(4, 100):
        d = float(n_pix * n_pix)
        ties = [t / d for t in rng.integers(1, n_pix * n_pix + 1, 4)]
        near = [np.nextafter(x, s) for x in ties for s in (0.0, 2.0)]
        for th in [*ties, *near, *rng.uniform(1e-4, 1.0, 4), 0.25, 1.0]:
            totals = np.arange(n_pix * n_pix + 1, dtype=np.float64)
            textured = totals / d < th
            limit = energy_limit(n_pix, float(th))
            assert np.array_equal(textured, np.arange(len(totals)) < limit), (n_pix, th)
            checked += 1
    assert checked == 96 * 18
