"""GGCM-E (Algorithm 1) and its classes (Eq. 11), pinned down by cases worked out by hand."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semantic_filter import (
    GgcmError,
    extract_patches,
    ggcm_classes,
    ggcm_e,
    ggcm_e_at,
    ggcm_e_reference,
)
from semantic_filter.ggcm import _quantize, class_count, region_energy, split_bounds

METHODS = ("reference", "numpy", "fast")


def noise(shape, seed=0):
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("value", [0, 117, 255])
def test_flat_patch_has_no_textured_region(method, value):
    patch = np.full((1, 33, 33), value, dtype=np.uint8)
    assert ggcm_e(patch, method=method).tolist() == [0]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("l", [9, 16, 25])
def test_uniform_noise_is_textured_everywhere(method, l):
    assert ggcm_e(noise((5, 33, 33)), l=l, method=method).tolist() == [l] * 5


@pytest.mark.parametrize("method", METHODS)
def test_left_half_textured_by_hand(method):
    # n = 33, l = 16: column bands are 0-8, 9-16, 17-24, 25-32 (array_split, first part larger).
    # Noise in columns 0-16 covers the first two bands of all four rows of regions: 8 regions.
    patch = np.full((33, 33), 90, dtype=np.uint8)
    patch[:, :17] = noise((33, 17), seed=1)
    assert ggcm_e(patch[None], method=method).tolist() == [8]
    # Noise in the top-left 9 x 9 only (exactly region (0, 0)): 1 region.
    patch = np.full((33, 33), 90, dtype=np.uint8)
    patch[:9, :9] = noise((9, 9), seed=2)
    assert ggcm_e(patch[None], method=method).tolist() == [1]
    # The same 9 x 9 noise one pixel to the right straddles regions (0, 0) and (0, 1);
    # region (0, 1) then holds 1 noisy column of 8, too little to pass th.
    patch = np.full((33, 33), 90, dtype=np.uint8)
    patch[:9, 1:10] = noise((9, 9), seed=2)
    assert ggcm_e(patch[None], method=method).tolist() == [1]


def test_hand_worked_energy_of_a_small_region():
    # f = [[0, 10], [10, 10]], L = 4: F = [[1, 4], [4, 4]];
    # gx = [[10, 0], [0, 0]], gy = [[10, 0], [0, 0]] -> g = [[14.14, 0], [0, 0]] -> G = [[4, 1], [1, 1]];
    # cells (1, 4) x1 and (4, 1) x3 -> E = (1/4)^2 + (3/4)^2 = 10/16.
    assert region_energy(np.array([[0, 10], [10, 10]]), levels=4) == pytest.approx(10 / 16, abs=0)
    # f = [[0, 2], [4, 4]], L = 4: F = rint([1, 2.5, 4, 4]) = [1, 2, 4, 4] (2.5 rounds to even);
    # g = [[sqrt 20, 2], [0, 0]] -> G = rint([4, 2.34, 1, 1]); cells (1,4), (2,2), (4,1) x2 -> 6/16.
    assert region_energy(np.array([[0, 2], [4, 4]]), levels=4) == pytest.approx(6 / 16, abs=0)
    assert _quantize(np.array([0.0, 2.0, 4.0]), 4).tolist() == [1, 2, 4]


def test_threshold_decides_textured():
    # A 2-level patch: every region has energy well above 0.25 at th = 0.25 but below 1.
    patch = (np.indices((32, 32)).sum(axis=0) % 2 * 200).astype(np.uint8)
    e = region_energy(patch[:8, :8], 16)
    assert 0.25 < e < 1
    assert ggcm_e(patch[None], l=16, th=0.25).tolist() == [0]
    assert ggcm_e(patch[None], l=16, th=min(1.0, e + 1e-9)).tolist() == [16]


@pytest.mark.parametrize(
    "l, table",
    [
        (9, [0, 1, 1, 2, 2, 3, 3, 4, 4, 5]),
        (16, [0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6]),
        (25, [0] + [1] * 4 + [2] * 4 + [3] * 4 + [4] * 4 + [5] * 4 + [6] * 4 + [7]),
    ],
)
def test_class_tables(l, table):
    assert ggcm_classes(np.arange(l + 1), l=l).tolist() == table
    assert class_count(l) == max(table)


def test_split_follows_array_split():
    starts, sizes = split_bounds(33, 4)
    assert starts.tolist() == [0, 9, 17, 25] and sizes.tolist() == [9, 8, 8, 8]


def test_border_patch_is_reflect_101():
    img = noise((40, 50), seed=3)
    padded = cv2.copyMakeBorder(img, 16, 16, 16, 16, cv2.BORDER_REFLECT_101)
    pts = np.array([[0, 0], [49, 39], [10.4, 20.6]], dtype=np.float32)
    got = extract_patches(img, pts, n=33)
    assert np.array_equal(got[0], padded[0:33, 0:33])
    assert np.array_equal(got[1], padded[39:72, 49:82])
    assert np.array_equal(got[2], padded[21:54, 10:43])  # centre = rint -> (x 10, y 21)


def test_ggcm_e_at_equals_ggcm_e_of_extracted_patches():
    img = cv2.GaussianBlur(noise((120, 160), seed=4), (0, 0), 2.0)
    img[:, :60] = 30
    pts = np.random.default_rng(5).uniform([0, 0], [159.4, 119.4], (300, 2)).astype(np.float32)
    at = ggcm_e_at(img, pts)
    assert np.array_equal(at, ggcm_e(extract_patches(img, pts), method="reference"))
    assert 0 < np.count_nonzero(at == 0) < len(at)  # both flat and textured patches occur
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    assert np.array_equal(ggcm_e_at(bgr, pts), at)


def test_ggcm_e_at_with_keypoints_sharing_a_centre():
    """Each distinct patch is computed once; every keypoint still gets its own patch's count."""
    img = cv2.GaussianBlur(noise((120, 160), seed=8), (0, 0), 1.5)
    img[:, :50] = 200
    rng = np.random.default_rng(9)
    base = rng.uniform([0, 0], [159.4, 119.4], (40, 2))
    # exact repeats, and points that round to the same centre, in shuffled order
    pts = np.concatenate([base, base, base + rng.uniform(-0.4, 0.4, base.shape)])
    pts = np.clip(pts[rng.permutation(len(pts))], 0, [159.4, 119.4]).astype(np.float32)
    at = ggcm_e_at(img, pts)
    assert np.array_equal(at, ggcm_e(extract_patches(img, pts), method="reference"))
    assert len(np.unique(np.rint(pts), axis=0)) < len(pts) // 2
    assert len(np.unique(at)) >= 3


def test_empty_inputs():
    assert ggcm_e(np.zeros((0, 33, 33), np.uint8)).shape == (0,)
    assert ggcm_e_at(noise((50, 50)), np.zeros((0, 2), np.float32)).shape == (0,)
    assert ggcm_classes(np.zeros(0, np.int64)).shape == (0,)


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: ggcm_e(np.zeros((2, 33, 33), np.uint16)), "uint8"),
        (lambda: ggcm_e(noise((2, 33, 33)), l=15), "perfect square"),
        (lambda: ggcm_e(noise((2, 33, 33)), l=1), "perfect square"),
        (lambda: ggcm_e(noise((2, 7, 7)), l=16), "too small"),
        (lambda: ggcm_e(noise((2, 33, 31))), "square patches"),
        (lambda: ggcm_e(noise((2, 33, 33)), th=0), "th"),
        (lambda: ggcm_e(noise((2, 33, 33)), method="gpu"), "method"),
        (lambda: ggcm_e_at(noise((50, 50)), np.array([[60.0, 5.0]])), "outside"),
        (lambda: ggcm_e_at(noise((50, 50)), np.array([1.0, 2.0])), "(N, 2)"),
        (lambda: ggcm_e_at(np.zeros((50, 50), np.float32), np.zeros((1, 2))), "uint8"),
        (lambda: ggcm_classes(np.array([17]), l=16), "0..16"),
        (lambda: ggcm_classes(np.array([1.5]), l=16), "integers"),
    ],
)
def test_bad_inputs_raise_ggcm_error(call, words):
    with pytest.raises(GgcmError, match=None) as info:
        call()
    assert isinstance(info.value, ValueError)
    assert words in str(info.value)


def test_reference_is_the_per_patch_definition():
    patches = noise((3, 33, 33), seed=6) // 40  # few gray levels: mixed energies
    counts = [ggcm_e_reference(p) for p in patches]
    assert ggcm_e(patches, method="fast").tolist() == counts
