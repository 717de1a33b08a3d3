"""The compiled GGCM-E kernel (numba, one core): the same arithmetic as the reference.

Why a kernel: a numpy batch spends its time allocating (N, h, w) temporaries for every region;
a loop that keeps one region in L1 does not. The arithmetic is the reference's, operation for
operation (``x / x_max * (L - 1) + 1`` in float64, then round-half-to-even, no fastmath), so the
counts are identical; ``tests/test_ggcm_fast.py`` checks that on tens of thousands of patches.

Tricks that change no result:

- ``F`` depends only on the pixel value and the region's maximum, both 0..255, so it is read from
  a (256, 256) table computed once with the reference formula (``intensity_table``).
- ``E < th`` is ``sum_cells count**2 < T`` for an integer T found once per region size
  (``energy_limit``), since ``t / N**2`` is monotone in t.
- The F-marginal ``sum_F count**2`` bounds the joint one from above (merging cells never lowers
  a sum of squares): when it is already below T the region is textured and its gradients are not
  computed. On KITTI frames that decides about two regions in three.
- The joint histogram is counted in three passes over the region's cell codes (count, read back,
  reset the touched cells), never cleared whole; G is computed in a loop of its own that vectorizes.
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


@njit(cache=True, nogil=True, boundscheck=False)
def energy_limit(n_pix, th):
    """The smallest integer T with ``T / n_pix**2 >= th`` (float64 division, as the reference).

    The division by a positive constant is monotone, so a region is textured exactly when its
    ``sum_cells count**2`` is below T: one integer comparison instead of a division per region.
    """
    d = np.float64(n_pix * n_pix)
    t = np.int64(th * d)
    while np.float64(t) / d < th:
        t += 1
    while t > 0 and np.float64(t - 1) / d >= th:
        t -= 1
    return t


@njit(cache=True, nogil=True, boundscheck=False)
def _intensity_codes(img, r0, c0, h, w, levels, ftab, fbuf, fhist):
    """F of every pixel of the region into fbuf (row-major) and its marginal ``sum_F count**2``."""
    f_max = img[r0, c0]
    for i in range(h):
        for j in range(w):
            f_max = max(f_max, img[r0 + i, c0 + j])
    row = ftab[f_max]
    k = 0
    for i in range(h):
        for j in range(w):
            q = row[img[r0 + i, c0 + j]]
            fbuf[k] = q
            fhist[q] += 1
            k += 1
    total = 0
    for q in range(1, levels + 1):
        total += fhist[q] * fhist[q]
        fhist[q] = 0
    return total


@njit(cache=True, nogil=True, boundscheck=False)
def _squared_gradients(img, r0, c0, h, w, sbuf):
    """gx**2 + gy**2 of every pixel into sbuf (row-major), 0 differences on the last row/column.

    Returns the largest value. The last row and column are their own loops so that the inner
    loop has no branch.
    """
    s_max = np.int32(0)
    k = 0
    for i in range(h - 1):
        for j in range(w - 1):
            v = np.int32(img[r0 + i, c0 + j])
            gx = np.int32(img[r0 + i + 1, c0 + j]) - v
            gy = np.int32(img[r0 + i, c0 + j + 1]) - v
            sbuf[k + j] = gx * gx + gy * gy
            s_max = max(s_max, sbuf[k + j])
        gx = np.int32(img[r0 + i + 1, c0 + w - 1]) - np.int32(img[r0 + i, c0 + w - 1])
        sbuf[k + w - 1] = gx * gx
        s_max = max(s_max, sbuf[k + w - 1])
        k += w
    for j in range(w - 1):
        gy = np.int32(img[r0 + h - 1, c0 + j + 1]) - np.int32(img[r0 + h - 1, c0 + j])
        sbuf[k + j] = gy * gy
        s_max = max(s_max, sbuf[k + j])
    sbuf[k + w - 1] = 0
    return s_max


@njit(cache=True, nogil=True, boundscheck=False)
def _joint_square_sum(n_pix, levels, fbuf, sbuf, s_max, hist):
    """``sum_cells count**2`` of the (F, G) histogram, G quantized with the reference formula.

    ``sum_cells count**2`` equals ``sum_pixels count[cell(pixel)]``: one pass counts, one reads
    the counts back, one resets only the touched cells.
    """
    g_max = np.sqrt(np.float64(s_max))
    scale = np.float64(levels - 1)
    for m in range(n_pix):  # no histogram access here, so this loop vectorizes
        g = np.rint(np.sqrt(np.float64(sbuf[m])) / g_max * scale + 1.0)
        sbuf[m] = (fbuf[m] - 1) * levels + np.int32(g) - 1
    for m in range(n_pix):
        hist[sbuf[m]] += 1
    total = 0
    for m in range(n_pix):
        total += hist[sbuf[m]]
    for m in range(n_pix):
        hist[sbuf[m]] = 0
    return total


@njit(cache=True, nogil=True, boundscheck=False)
def _region_textured(img, r0, c0, h, w, levels, limit, ftab, bufs, hist):
    """Whether the region img[r0:r0+h, c0:c0+w] is textured: ``sum_cells count**2 < limit``.

    Merging cells never lowers a sum of squares, so the (F, G) sum is at most the F-marginal
    sum: when the marginal is already below the limit the region is textured and its gradients
    are never computed (about two regions in three on KITTI frames).
    """
    fbuf = bufs[0]
    sbuf = bufs[1]
    if _intensity_codes(img, r0, c0, h, w, levels, ftab, fbuf, hist) < limit:
        return True
    s_max = _squared_gradients(img, r0, c0, h, w, sbuf)
    if s_max == 0:  # G is 1 everywhere: the joint histogram is the F marginal, already >= limit
        return False
    return _joint_square_sum(h * w, levels, fbuf, sbuf, s_max, hist) < limit


@njit(cache=True, nogil=True, boundscheck=False)
def _patch_count(img, r0, c0, starts, sizes, levels, limits, ftab, bufs, hist):
    """GGCM-E of the patch whose top-left corner is img[r0, c0]: the number of textured regions."""
    count = 0
    for a in range(len(starts)):
        for b in range(len(starts)):
            count += _region_textured(
                img,
                r0 + starts[a],
                c0 + starts[b],
                sizes[a],
                sizes[b],
                levels,
                limits[a, b],
                ftab,
                bufs,
                hist,
            )
    return count


@njit(cache=True, nogil=True, boundscheck=False)
def _workspace(sizes, levels, th):
    """Per-region limits (side, side) int64, pixel buffers (2, max region) int32, histogram."""
    side = len(sizes)
    limits = np.empty((side, side), dtype=np.int64)
    for a in range(side):
        for b in range(side):
            limits[a, b] = energy_limit(sizes[a] * sizes[b], th)
    bufs = np.empty((2, sizes.max() * sizes.max()), dtype=np.int32)
    hist = np.zeros(levels * levels + 1, dtype=np.int32)
    return limits, bufs, hist


@njit(cache=True, nogil=True, boundscheck=False)
def counts_of_patches(patches, starts, sizes, levels, th, ftab):
    """GGCM-E of each patch of a (N, n, n) uint8 stack -> (N,) int64."""
    out = np.empty(patches.shape[0], dtype=np.int64)
    limits, bufs, hist = _workspace(sizes, levels, th)
    for p in range(patches.shape[0]):
        out[p] = _patch_count(patches[p], 0, 0, starts, sizes, levels, limits, ftab, bufs, hist)
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def counts_at_corners(padded, corners_rc, starts, sizes, levels, th, ftab):
    """GGCM-E of the n x n patches of a padded image at (N, 2) int64 top-left (row, col) corners."""
    out = np.empty(corners_rc.shape[0], dtype=np.int64)
    limits, bufs, hist = _workspace(sizes, levels, th)
    for p in range(corners_rc.shape[0]):
        out[p] = _patch_count(
            padded,
            corners_rc[p, 0],
            corners_rc[p, 1],
            starts,
            sizes,
            levels,
            limits,
            ftab,
            bufs,
            hist,
        )
    return out
