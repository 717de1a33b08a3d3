"""The GGCM-E texture descriptor (Algorithm 1 of Li, Shao, Wang, Electronics 2024) and its classes.

For one n x n gray patch and parameters ``l`` (a perfect square) and ``th``:

1. split the patch into a sqrt(l) x sqrt(l) grid of S-regions, rows and columns split as
   ``numpy.array_split`` splits them (first parts larger);
2. in each region f, forward differences ``gx = f(i+1, j) - f(i, j)`` (down the rows) and
   ``gy = f(i, j+1) - f(i, j)`` (along the columns), 0 on the last row / column; ``g = |(gx, gy)|``;
3. quantize with the region's own maxima into L = l levels: ``F = rint(f / f_max * (L-1) + 1)``,
   ``G = rint(g / g_max * (L-1) + 1)`` in float64 (all 1 where the maximum is 0);
4. the joint histogram h(F, G), normalized to sum 1, has energy ``E = sum h**2``;
5. the region is textured when ``E < th``; GGCM-E is the number of textured regions, 0..l.

``E`` is computed as ``sum(count**2) / N**2`` (N pixels in the region): the same number as
summing the squares of the normalized histogram, but exact up to one rounding, so every
implementation agrees bit for bit at the threshold.

Eq. 11 groups the counts into classes: with ``c = sqrt(l) - 1`` and ``C = (l - 1) / c + 1``,
a count k in 1..l-1 is class ceil(k / c), k = l is class C, and k = 0 is class 0 (no texture).
"""

from __future__ import annotations

import logging
import math
from functools import lru_cache

import cv2
import numpy as np

log = logging.getLogger(__name__)

METHODS = ("fast", "numpy", "reference")


class GgcmError(ValueError):
    """A GGCM-E input or parameter is invalid (wrong dtype or shape, non-square l, tiny n)."""


def grid_side(l: int) -> int:
    """sqrt(l) for a perfect square l >= 4, else GgcmError."""
    if isinstance(l, bool) or not isinstance(l, (int, np.integer)):
        raise GgcmError(f"l must be an integer perfect square (9, 16, 25), got {l!r}")
    side = math.isqrt(int(l)) if l > 0 else 0
    if l < 4 or side * side != l:
        raise GgcmError(f"l must be a perfect square >= 4 (9, 16, 25), got {l}")
    return side


def check_params(n: int, l: int, th: float) -> int:
    """Validate (n, l, th) and return the grid side sqrt(l).

    Every region must be at least 2 x 2 pixels, otherwise it has no gradient: n >= 2 sqrt(l).
    """
    side = grid_side(l)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 * side:
        raise GgcmError(
            f"patch size n={n!r} is too small for a {side}x{side} grid (l={l}): "
            f"need an integer n >= {2 * side} so that every region is at least 2x2 pixels"
        )
    if not (isinstance(th, (int, float, np.floating)) and math.isfinite(th) and 0 < th <= 1):
        raise GgcmError(f"threshold th must be a number in (0, 1], got {th!r}")
    return side


def split_bounds(n: int, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Starts and sizes ((side,) int64 each) of ``numpy.array_split(range(n), side)``."""
    parts = np.array_split(np.arange(n), side)
    starts = np.array([p[0] for p in parts], dtype=np.int64)
    sizes = np.array([len(p) for p in parts], dtype=np.int64)
    return starts, sizes


def _quantize(x: np.ndarray, levels: int) -> np.ndarray:
    """rint(x / max(x) * (L-1) + 1) as int64, or all 1 when max(x) is 0 (float64, as specified)."""
    m = x.max()
    if m == 0:
        return np.ones(x.shape, dtype=np.int64)
    return np.rint(x / m * (levels - 1) + 1).astype(np.int64)


def region_energy(region: np.ndarray, levels: int) -> float:
    """Energy E of the gray-gradient co-occurrence histogram of one region (steps 2-4).

    Args:
        region: (h, w) gray values, any integer or float dtype.
        levels: the number of quantization levels L (= l).

    Returns:
        E in (0, 1]; 1 means a single occupied (F, G) cell.
    """
    f = np.asarray(region, dtype=np.float64)
    gx = np.zeros_like(f)
    gx[:-1, :] = f[1:, :] - f[:-1, :]
    gy = np.zeros_like(f)
    gy[:, :-1] = f[:, 1:] - f[:, :-1]
    g = np.sqrt(gx**2 + gy**2)
    hist = np.zeros((levels, levels), dtype=np.int64)
    np.add.at(hist, (_quantize(f, levels) - 1, _quantize(g, levels) - 1), 1)
    return float(int((hist**2).sum())) / float(f.size**2)


def ggcm_e_reference(patch: np.ndarray, l: int = 16, th: float = 0.25) -> int:
    """GGCM-E of one (n, n) patch, written as plainly as the algorithm: the specification.

    Slow (about a millisecond a patch); :func:`ggcm_e` must give the same counts.
    """
    patch = np.asarray(patch)
    side = check_params(patch.shape[0], l, th)
    rows = np.array_split(np.arange(patch.shape[0]), side)
    cols = np.array_split(np.arange(patch.shape[1]), side)
    textured = 0
    for r in rows:
        for c in cols:
            region = patch[r[0] : r[-1] + 1, c[0] : c[-1] + 1]
            if region_energy(region, l) < th:
                textured += 1
    return textured


def _quantize_batch(x: np.ndarray, levels: int) -> np.ndarray:
    """Per-item version of :func:`_quantize` for a (N, h, w) float64 stack -> int64."""
    m = x.max(axis=(1, 2), keepdims=True)
    safe = np.where(m == 0, 1.0, m)
    q = np.rint(x / safe * (levels - 1) + 1).astype(np.int64)
    return np.where(m == 0, 1, q)


def _ggcm_e_numpy(patches: np.ndarray, l: int, th: float) -> np.ndarray:
    """The algorithm vectorized over patches with numpy (one region of every patch at a time)."""
    side = check_params(patches.shape[1], l, th)
    starts, sizes = split_bounds(patches.shape[1], side)
    counts = np.zeros(len(patches), dtype=np.int64)
    offsets = np.arange(len(patches), dtype=np.int64)[:, None, None] * (l * l)
    for r0, h in zip(starts, sizes):
        for c0, w in zip(starts, sizes):
            f = patches[:, r0 : r0 + h, c0 : c0 + w].astype(np.float64)
            gx = np.zeros_like(f)
            gx[:, :-1, :] = f[:, 1:, :] - f[:, :-1, :]
            gy = np.zeros_like(f)
            gy[:, :, :-1] = f[:, :, 1:] - f[:, :, :-1]
            g = np.sqrt(gx**2 + gy**2)
            cell = (_quantize_batch(f, l) - 1) * l + _quantize_batch(g, l) - 1
            hist = np.bincount((cell + offsets).ravel(), minlength=len(patches) * l * l)
            square_sum = (hist.reshape(len(patches), -1) ** 2).sum(axis=1)
            counts += (square_sum.astype(np.float64) / float(h * w * h * w)) < th
    return counts


@lru_cache(maxsize=8)
def _intensity_table(levels: int) -> np.ndarray:
    from ._kernels import intensity_table

    return intensity_table(levels)


def as_gray(image: np.ndarray, what: str = "image") -> np.ndarray:
    """(H, W) uint8 from gray, BGR or BGRA uint8; anything else is a GgcmError."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise GgcmError(f"{what}: expected uint8 pixels, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise GgcmError(
            f"{what}: expected an (H, W) gray or (H, W, 3) BGR image, got {image.shape}"
        )
    return np.ascontiguousarray(image)


def _as_patch_stack(patches: np.ndarray) -> np.ndarray:
    """(N, n, n) uint8 from a gray or BGR stack, else GgcmError."""
    patches = np.asarray(patches)
    if patches.dtype != np.uint8:
        raise GgcmError(f"patches: expected uint8 pixels, got {patches.dtype}")
    if patches.ndim == 4 and patches.shape[3] in (3, 4) and len(patches):
        patches = np.stack([as_gray(p, "patch") for p in patches])
    if patches.ndim != 3 or patches.shape[1] != patches.shape[2]:
        raise GgcmError(
            f"patches: expected an (N, n, n) stack of square patches, got {patches.shape}"
        )
    return np.ascontiguousarray(patches)


def ggcm_e(patches: np.ndarray, l: int = 16, th: float = 0.25, method: str = "fast") -> np.ndarray:
    """GGCM-E counts of a stack of square gray patches.

    Args:
        patches: (N, n, n) uint8 gray (or (N, n, n, 3) BGR, converted to gray).
        l: regions per patch, a perfect square (9, 16, 25); also the number of levels L.
        th: energy threshold below which a region counts as textured.
        method: "fast" (compiled kernel), "numpy" (vectorized) or "reference" (per-patch loop);
            all three give identical counts.

    Returns:
        (N,) int64 counts in 0..l.
    """
    patches = _as_patch_stack(patches)
    side = check_params(patches.shape[1], l, th)
    if method not in METHODS:
        raise GgcmError(f"method must be one of {METHODS}, got {method!r}")
    if len(patches) == 0:
        return np.zeros(0, dtype=np.int64)
    if method == "reference":
        return np.array([ggcm_e_reference(p, l, th) for p in patches], dtype=np.int64)
    if method == "numpy":
        return _ggcm_e_numpy(patches, l, th)
    from ._kernels import counts_of_patches

    starts, sizes = split_bounds(patches.shape[1], side)
    return counts_of_patches(patches, starts, sizes, int(l), float(th), _intensity_table(int(l)))


def class_count(l: int = 16) -> int:
    """C, the number of texture classes for l (Eq. 11): 5 for 9, 6 for 16, 7 for 25."""
    c = grid_side(l) - 1
    return (l - 1) // c + 1


def ggcm_classes(counts: np.ndarray, l: int = 16) -> np.ndarray:
    """Class of each GGCM-E count (Eq. 11).

    Args:
        counts: (N,) integer counts in 0..l.
        l: the l the counts were computed with.

    Returns:
        (N,) int64 classes: 0 for count 0 (no texture), ceil(k / c) for k in 1..l-1 with
        c = sqrt(l) - 1, and C = (l - 1) / c + 1 for k = l.
    """
    c = grid_side(l) - 1
    counts = np.asarray(counts)
    if counts.size and (not np.issubdtype(counts.dtype, np.integer)):
        raise GgcmError(f"counts must be integers, got {counts.dtype}")
    counts = counts.astype(np.int64)
    if counts.size and (counts.min() < 0 or counts.max() > l):
        raise GgcmError(f"counts must lie in 0..{l}, got {counts.min()}..{counts.max()}")
    classes = -(-counts // c)  # ceil for non-negative integers
    return np.where(counts == l, class_count(l), classes)


def _padded_and_corners(image: np.ndarray, points_xy: np.ndarray, n: int):
    """Reflect-pad the image and find each patch's top-left corner in the padded image.

    The centre of a patch is the rounded keypoint position (rint); its rows run from
    ``cy - n // 2`` to ``cy - n // 2 + n - 1``. The image is padded by ``n // 2 + 1`` with
    BORDER_REFLECT_101, enough for any keypoint in [-0.5, W - 0.5) x [-0.5, H - 0.5) even after
    rounding.

    Returns:
        padded (H + 2p, W + 2p) uint8 and corners (N, 2) int64 (row, col) into it.
    """
    gray = as_gray(image)
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise GgcmError(f"points_xy: expected an (N, 2) array of pixel (x, y), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise GgcmError("points_xy: all coordinates must be finite")
    h, w = gray.shape
    centre = np.rint(pts).astype(np.int64)
    outside = (centre[:, 0] < 0) | (centre[:, 0] >= w) | (centre[:, 1] < 0) | (centre[:, 1] >= h)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise GgcmError(
            f"points_xy[{i}] = {tuple(pts[i])} lies outside the {w}x{h} image "
            f"({int(outside.sum())} points outside)"
        )
    pad = n // 2 + 1
    padded = cv2.copyMakeBorder(gray, pad, pad, pad, pad, cv2.BORDER_REFLECT_101)
    corners = np.stack([centre[:, 1], centre[:, 0]], axis=1) - n // 2 + pad
    return padded, np.ascontiguousarray(corners)


def extract_patches(image: np.ndarray, points_xy: np.ndarray, n: int = 33) -> np.ndarray:
    """The n x n gray patches centred on keypoints, reflected (BORDER_REFLECT_101) at the border.

    Args:
        image: (H, W) uint8 gray or (H, W, 3) BGR.
        points_xy: (N, 2) pixel coordinates (x right, y down); the centre is their rint.
        n: patch side in pixels (>= 1).

    Returns:
        (N, n, n) uint8.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise GgcmError(f"patch size n must be a positive integer, got {n!r}")
    padded, corners = _padded_and_corners(image, points_xy, n)
    rows = corners[:, 0, None, None] + np.arange(n)[None, :, None]
    cols = corners[:, 1, None, None] + np.arange(n)[None, None, :]
    return padded[rows, cols]


def ggcm_e_at(
    image: np.ndarray,
    points_xy: np.ndarray,
    n: int = 33,
    l: int = 16,
    th: float = 0.25,
) -> np.ndarray:
    """GGCM-E of the n x n patch around each keypoint of one image (no patch copies are made).

    Args:
        image: (H, W) uint8 gray or (H, W, 3) BGR.
        points_xy: (N, 2) pixel coordinates (x right, y down).
        n, l, th: patch side in pixels, regions per patch, energy threshold.

    Returns:
        (N,) int64 counts in 0..l, equal to ``ggcm_e(extract_patches(image, points_xy, n), l, th)``.
    """
    side = check_params(n, l, th)
    padded, corners = _padded_and_corners(image, points_xy, n)
    if len(corners) == 0:
        return np.zeros(0, dtype=np.int64)
    from ._kernels import counts_at_corners

    # Keypoints of neighbouring pyramid levels often round to the same centre (about one in
    # six of 2000 ORB keypoints on a KITTI frame): each distinct patch is computed once.
    keys = corners[:, 0] * padded.shape[1] + corners[:, 1]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    starts, sizes = split_bounds(n, side)
    counts = counts_at_corners(
        padded, corners[first], starts, sizes, int(l), float(th), _intensity_table(int(l))
    )
    return counts[inverse.reshape(-1)]
