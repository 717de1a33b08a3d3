"""The compiled GGCM-E kernel (numba, one core): the same arithmetic as the reference.

Why a kernel: a numpy batch spends its time allocating (N, h, w) temporaries for every region;
a loop that keeps one patch in L1 does not. The arithmetic is the reference's, operation for
operation (``x / x_max * (L - 1) + 1`` in float64, then round-half-to-even, no fastmath), so the
counts are identical; ``tests/test_ggcm_fast.py`` checks that on tens of thousands of patches.

How a patch is walked: band by band, a band being one row of S-regions (for n = 33, l = 16: four
bands of 9, 8, 8, 8 image rows, each holding four regions side by side). Work that does not
depend on the region is done over the whole band width at once, where the loops are long enough
to vectorize; only what needs a region's own maximum is done region by region.

Tricks that change no result:

- The image is read through a flat view with unsigned offsets. With signed indices numba adds a
  negative-index check to every access, which keeps LLVM from vectorizing the short rows.
- Each region's maximum and minimum come from per-column maxima and minima of its band. A
  constant region (maximum = minimum) puts every pixel in one (F, G) cell: never textured, and
  none of its pixels is visited again.
- ``F`` depends only on the pixel value and the region's maximum, both 0..255, so it is read from
  a (256, 256) table computed once with the reference formula (``intensity_table``).
- ``E < th`` is ``sum_cells count**2 < T`` for an integer T found once per region size
  (``energy_limit``), since ``t / N**2`` is monotone in t.
- The F-marginal ``sum_F count**2`` bounds the joint one from above (merging cells never lowers
  a sum of squares): when it is already below T the region is textured and its gradients are not
  computed. On KITTI frames that decides about two regions in three.
- With at most 16 levels and region rows of at most 15 pixels (l = 9 and 16 at n = 33) the F
  counts live in registers, not memory: each pixel adds ``1 << 4 * (F - 1)`` to one 64-bit word
  of sixteen 4-bit counters, and at the end of each row the word is split into two words of
  eight 8-bit counters (regions of at most 225 pixels). Other sizes count in an array.
- Gradients are computed for a whole band at once, the differences that would cross a region's
  last row or column set to 0 as the specification says, and only for bands with a region left
  undecided by the F bound.
- The joint histogram is counted in a small array, then summed and cleared cell by cell (a loop
  that vectorizes) rather than read back pixel by pixel.
- Compiled without Python's zero-division checks (``error_model="numpy"``; see ``kernel``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

U = np.uint64  # offsets into the flat image are unsigned: no negative-index check per access

# error_model="numpy": float division gives inf instead of raising, so numba adds no zero test
# to each division (none here can be by zero: a region that is not constant has g_max > 0).
# That lets the G quantization loop vectorize: about 5 % of the kernel's time.
kernel = njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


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


@kernel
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


@kernel
def _f_square_sum_packed(flat, base, stride, h, w, shift_row):
    """``sum_F count**2`` of a region, counted in registers (levels <= 16, rows <= 15 pixels).

    ``shift_row[f]`` is ``4 * (F - 1)``: a row adds one to F's 4-bit counter of ``nibbles``
    (at most 15 per row, so no counter overflows); the even and odd counters are then added
    into the 8-bit counters of ``even`` and ``odd``.
    """
    low4 = U(0x0F0F0F0F0F0F0F0F)
    even = U(0)
    odd = U(0)
    for i in range(h):
        off = base + i * stride
        nibbles = U(0)
        for j in range(w):
            nibbles += U(1) << U(shift_row[flat[off + j]])
        even += nibbles & low4
        odd += (nibbles >> U(4)) & low4
    total = 0
    for b in range(8):
        x = np.int64((even >> U(8 * b)) & U(255))
        y = np.int64((odd >> U(8 * b)) & U(255))
        total += x * x + y * y
    return total


@kernel
def _f_square_sum_counted(flat, base, stride, h, w, f_row, levels, f_hist):
    """``sum_F count**2`` of a region with an array of counts (any size, any number of levels)."""
    for i in range(h):
        off = base + i * stride
        for j in range(w):
            f_hist[f_row[flat[off + j]]] += 1
    total = 0
    for q in range(1, levels + 1):
        total += f_hist[q] * f_hist[q]
        f_hist[q] = 0
    return total


@kernel
def _f_codes(flat, base, stride, h, w, f_row, f_code, k0, n):
    """F of a region's pixels into ``f_code``, laid out as the band (rows of n, from column k0)."""
    for i in range(h):
        off = base + i * stride
        k = i * n + k0
        for j in range(w):
            f_code[k + j] = f_row[flat[off + j]]


@kernel
def _band_gradients(flat, band, stride, h, n, last_col, sq):
    """gx**2 + gy**2 of every pixel of a band of h rows and n columns into ``sq`` (band layout).

    gx runs down the rows and is 0 on the band's last row; gy runs along the columns and is 0
    on each region's last column (``last_col[j]`` is 0 there, else 1).
    """
    one = U(1)
    for i in range(h - one):
        off = band + i * stride
        k = i * n
        for j in range(n - one):
            v = np.int32(flat[off + j])
            gx = np.int32(flat[off + stride + j]) - v
            gy = (np.int32(flat[off + j + one]) - v) * last_col[j]
            sq[k + j] = gx * gx + gy * gy
        gx = np.int32(flat[off + stride + n - one]) - np.int32(flat[off + n - one])
        sq[k + n - one] = gx * gx
    off = band + (h - one) * stride
    k = (h - one) * n
    for j in range(n - one):
        gy = (np.int32(flat[off + j + one]) - np.int32(flat[off + j])) * last_col[j]
        sq[k + j] = gy * gy
    sq[k + n - one] = 0


@kernel
def _joint_square_sum(h, w, k0, n, levels, f_code, sq, cell, hist):
    """``sum_cells count**2`` of the (F, G) histogram of a region, G with the reference formula.

    The region's F codes and squared gradients are in band layout, from column k0. The region
    is not constant, so its largest gradient is positive.
    """
    s_max = np.int32(0)
    for i in range(h):
        k = i * n + k0
        for j in range(w):
            s_max = max(s_max, sq[k + j])
    g_max = np.sqrt(np.float64(s_max))
    scale = np.float64(levels - 1)
    lv = np.int32(levels)
    m = U(0)
    for i in range(h):
        k = i * n + k0
        for j in range(w):
            g = np.rint(np.sqrt(np.float64(sq[k + j])) / g_max * scale + 1.0)
            cell[m + j] = (np.int32(f_code[k + j]) - 1) * lv + np.int32(g) - 1
        m += w
    for m in range(h * w):
        hist[U(cell[m])] += 1
    total = 0
    for c in range(hist.shape[0]):
        v = np.int64(hist[c])
        total += v * v
        hist[c] = 0
    return total


@kernel
def counts_at_corners(padded, corners_rc, starts, sizes, levels, th, ftab):
    """GGCM-E of the n x n patches of a padded image at (N, 2) int64 top-left (row, col) corners.

    Returns (N,) int64 counts of textured regions, 0..side**2.
    """
    side = len(sizes)
    n = U(starts[-1] + sizes[-1])
    limits = np.empty((side, side), dtype=np.int64)
    for a in range(side):
        for b in range(side):
            limits[a, b] = energy_limit(sizes[a] * sizes[b], th)
    # registers for the F counts, and 8-bit joint counts, when they cannot overflow
    packed = levels <= 16 and sizes.max() <= 15
    shifts = (ftab.astype(np.int32) - 1) * 4
    shift_tab = shifts.astype(np.uint8)
    f_hist = np.zeros(levels + 1, dtype=np.int64)
    hist8 = np.zeros(levels * levels, dtype=np.uint8)
    hist64 = np.zeros(levels * levels, dtype=np.int64)
    last_col = np.ones(n, dtype=np.int32)
    for b in range(side):
        last_col[starts[b] + sizes[b] - 1] = 0

    h_max = U(sizes.max())
    f_code = np.empty(h_max * n, dtype=np.uint8)
    sq = np.empty(h_max * n, dtype=np.int32)
    cell = np.empty(h_max * h_max, dtype=np.int32)
    col_max = np.empty(n, dtype=np.uint8)
    col_min = np.empty(n, dtype=np.uint8)
    undecided = np.zeros(side, dtype=np.bool_)
    flat = padded.ravel()
    stride = U(padded.shape[1])
    u_starts = starts.astype(np.uint64)
    u_sizes = sizes.astype(np.uint64)

    out = np.empty(corners_rc.shape[0], dtype=np.int64)
    for p in range(corners_rc.shape[0]):
        corner = U(corners_rc[p, 0]) * stride + U(corners_rc[p, 1])
        count = 0
        for a in range(side):
            band = corner + u_starts[a] * stride
            h = u_sizes[a]
            for j in range(n):
                col_max[j] = flat[band + j]
                col_min[j] = flat[band + j]
            for i in range(U(1), h):
                off = band + i * stride
                for j in range(n):
                    col_max[j] = max(col_max[j], flat[off + j])
                    col_min[j] = min(col_min[j], flat[off + j])

            any_undecided = False
            for b in range(side):
                k0 = u_starts[b]
                w = u_sizes[b]
                undecided[b] = False
                f_max = np.uint8(0)
                f_min = np.uint8(255)
                for j in range(k0, k0 + w):
                    f_max = max(f_max, col_max[j])
                    f_min = min(f_min, col_min[j])
                if f_max == f_min:  # constant: one (F, G) cell, E = 1, never textured
                    continue
                if packed:
                    f_sum = _f_square_sum_packed(flat, band + k0, stride, h, w, shift_tab[f_max])
                else:
                    f_sum = _f_square_sum_counted(
                        flat, band + k0, stride, h, w, ftab[f_max], levels, f_hist
                    )
                if f_sum < limits[a, b]:  # the joint sum is smaller still: textured
                    count += 1
                    continue
                _f_codes(flat, band + k0, stride, h, w, ftab[f_max], f_code, k0, n)
                undecided[b] = True
                any_undecided = True

            if not any_undecided:
                continue
            _band_gradients(flat, band, stride, h, n, last_col, sq)
            for b in range(side):
                if not undecided[b]:
                    continue
                if packed:
                    total = _joint_square_sum(
                        h, u_sizes[b], u_starts[b], n, levels, f_code, sq, cell, hist8
                    )
                else:
                    total = _joint_square_sum(
                        h, u_sizes[b], u_starts[b], n, levels, f_code, sq, cell, hist64
                    )
                count += total < limits[a, b]
        out[p] = count
    return out


def counts_of_patches(patches, starts, sizes, levels, th, ftab):
    """GGCM-E of each patch of a (N, n, n) uint8 stack -> (N,) int64.

    The stack is read as one tall image whose patch p has its top-left corner at row p * n.
    """
    count, n = patches.shape[0], patches.shape[1]
    tall = np.ascontiguousarray(patches).reshape(count * n, n)
    corners = np.zeros((count, 2), dtype=np.int64)
    corners[:, 0] = np.arange(count, dtype=np.int64) * n
    return counts_at_corners(tall, corners, starts, sizes, levels, th, ftab)
