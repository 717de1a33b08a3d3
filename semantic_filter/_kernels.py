"""The compiled GGCM-E kernel (numba, one core): the same arithmetic as the reference.

Why a kernel: a numpy batch spends its time allocating (N, h, w) temporaries for every region;
a loop that keeps one region in registers and L1 reaches the real-time goal (2000 keypoints of a
KITTI frame in a few milliseconds). The arithmetic is the reference's, operation for operation
(``f / f_max * (L - 1) + 1`` in float64, then round-half-to-even), so the counts are identical;
``tests/test_ggcm_fast.py`` checks that on thousands of patches.

Two tricks that change no result:

- ``F`` depends only on the pixel value and the region's maximum, both 0..255, so it is read from
  a (256, 256) table computed once with the reference formula (``intensity_table``).
- The energy numerator ``sum_cells count**2`` is accumulated while counting: raising a cell from
  ``c`` to ``c + 1`` adds ``2c + 1``. A second pass over the region's pixels resets only the cells
  it touched, instead of clearing all ``L * L`` cells.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def intensity_table(levels: int) -> np.ndarray:
    """F for every (f_max, f) pair: (256, 256) uint8, row f_max, column f; row 0 is all 1.

    Entries with f > f_max never occur and are left at 1.
    """
    table = np.ones((256, 256), dtype=np.uint8)
    f = np.arange(256, dtype=np.float64)
    for f_max in range(1, 256):
        q = np.rint(f[: f_max + 1] / np.float64(f_max) * (levels - 1) + 1)
        table[f_max, : f_max + 1] = q.astype(np.uint8)
    return table


@njit(cache=True, nogil=True)
def _region_square_sum(img, r0, c0, h, w, levels, ftab, sbuf, hist):
    """sum over (F, G) cells of count**2 for the region img[r0:r0+h, c0:c0+w]."""
    f_max = 0
    s_max = 0
    k = 0
    for i in range(h):
        for j in range(w):
            v = np.int32(img[r0 + i, c0 + j])
            gx = np.int32(img[r0 + i + 1, c0 + j]) - v if i < h - 1 else np.int32(0)
            gy = np.int32(img[r0 + i, c0 + j + 1]) - v if j < w - 1 else np.int32(0)
            s = gx * gx + gy * gy
            sbuf[k] = s
            k += 1
            f_max = max(f_max, v)
            s_max = max(s_max, s)
    g_max = np.sqrt(np.float64(s_max))
    scale = np.float64(levels - 1)
    if s_max == 0:
        sbuf[: h * w] = 1
    else:
        for m in range(h * w):
            sbuf[m] = np.int32(np.rint(np.sqrt(np.float64(sbuf[m])) / g_max * scale + 1.0))
    total = 0
    k = 0
    for i in range(h):
        for j in range(w):
            cell = (np.int32(ftab[f_max, img[r0 + i, c0 + j]]) - 1) * levels + sbuf[k] - 1
            total += 2 * hist[cell] + 1
            hist[cell] += 1
            k += 1
    k = 0
    for i in range(h):
        for j in range(w):
            cell = (np.int32(ftab[f_max, img[r0 + i, c0 + j]]) - 1) * levels + sbuf[k] - 1
            hist[cell] = 0
            k += 1
    return total


@njit(cache=True, nogil=True)
def _patch_count(img, r0, c0, starts, sizes, levels, th, ftab, sbuf, hist):
    """GGCM-E of the patch whose top-left corner is img[r0, c0]: the number of textured regions."""
    count = 0
    for a in range(len(starts)):
        for b in range(len(starts)):
            h = sizes[a]
            w = sizes[b]
            total = _region_square_sum(
                img, r0 + starts[a], c0 + starts[b], h, w, levels, ftab, sbuf, hist
            )
            n_pix = h * w
            if np.float64(total) / np.float64(n_pix * n_pix) < th:
                count += 1
    return count


@njit(cache=True, nogil=True)
def counts_of_patches(patches, starts, sizes, levels, th, ftab):
    """GGCM-E of each patch of a (N, n, n) uint8 stack -> (N,) int64."""
    out = np.empty(patches.shape[0], dtype=np.int64)
    sbuf = np.empty(sizes.max() * sizes.max(), dtype=np.int32)
    hist = np.zeros(levels * levels, dtype=np.int32)
    for p in range(patches.shape[0]):
        out[p] = _patch_count(patches[p], 0, 0, starts, sizes, levels, th, ftab, sbuf, hist)
    return out


@njit(cache=True, nogil=True)
def counts_at_corners(padded, corners_rc, starts, sizes, levels, th, ftab):
    """GGCM-E of the n x n patches of a padded image at (N, 2) int64 top-left (row, col) corners."""
    out = np.empty(corners_rc.shape[0], dtype=np.int64)
    sbuf = np.empty(sizes.max() * sizes.max(), dtype=np.int32)
    hist = np.zeros(levels * levels, dtype=np.int32)
    for p in range(corners_rc.shape[0]):
        out[p] = _patch_count(
            padded, corners_rc[p, 0], corners_rc[p, 1], starts, sizes, levels, th, ftab, sbuf, hist
        )
    return out
