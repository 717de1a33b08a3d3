"""Texture images for the synthetic scenes: photo collages, corner-rich shapes, dense patterns.

Every generator takes a ``numpy.random.Generator`` and returns a (H, W) float32 image in grey
levels 0..255, so one seed always gives the same pixels. Two families matter for the ablations:

* *trackable* textures (photo collages from the KITTI demo clip, random blocks, smooth paint with
  shapes): many corners, none of them repeated, so ORB matches are right;
* *dense* textures (foliage-like leaf blobs, fine checker tiles, a tiled carpet motif): strong
  high-frequency and repetitive structure, where ORB fires a lot and matches go wrong.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from ..registry import demo_path

log = logging.getLogger(__name__)

# The demo clip shipped with pyvslam (KITTI 07, CC BY-NC-SA 3.0): the photo source.
DEMO_IMAGES = demo_path() / "images"


def load_photos(folder: Path = DEMO_IMAGES, every: int = 7) -> list[np.ndarray]:
    """Every ``every``-th gray image of ``folder`` (sorted by name), as (H, W) uint8 arrays.

    Returns an empty list (and logs a warning) when the folder holds no images, so that the
    scenes fall back to procedural textures instead of failing.
    """
    paths = sorted(folder.glob("*.jpg")) + sorted(folder.glob("*.png"))
    photos = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths[::every]]
    photos = [p for p in photos if p is not None]
    if not photos:
        log.warning("no photos in %s: synthetic scenes use procedural textures only", folder)
    return photos


def _fine_energy_ratio(patch: np.ndarray) -> float:
    """Share of gradient energy at the finest scale; high for foliage, low for facades/cars."""
    p = patch.astype(np.float32)
    fine = p - cv2.GaussianBlur(p, (0, 0), 1.0)
    coarse = cv2.GaussianBlur(p, (0, 0), 1.0) - cv2.GaussianBlur(p, (0, 0), 4.0)
    return float((fine**2).mean() / ((coarse**2).mean() + 1e-6))


def photo_crop(
    photos: list[np.ndarray], rng: np.random.Generator, size_wh: tuple[int, int]
) -> np.ndarray:
    """A crop of a random photo resized to ``size_wh``, avoiding flat and foliage-like areas.

    Up to 20 candidates are tried; the first with enough contrast and little fine-scale energy
    (trees in KITTI are mostly fine-scale) wins, else the last one is used.
    """
    w, h = size_wh
    patch = photos[0]
    for _ in range(20):
        photo = photos[int(rng.integers(len(photos)))]
        ph, pw = photo.shape
        cw = int(rng.integers(min(pw, 160), min(pw, 420) + 1))
        ch = max(16, min(ph, round(cw * h / w)))
        x0 = int(rng.integers(0, pw - cw + 1))
        y0 = int(rng.integers(0, ph - ch + 1))
        patch = photo[y0 : y0 + ch, x0 : x0 + cw]
        if patch.std() > 25 and _fine_energy_ratio(patch[::2, ::2]) < 0.55:
            break
    return cv2.resize(patch, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)


def smooth_noise(
    rng: np.random.Generator, shape: tuple[int, int], scale_px: float, octaves: int = 4
) -> np.ndarray:
    """Band-limited value noise in [-1, 1]: the sum of ``octaves`` upsampled random grids.

    Args:
        shape: (H, W) of the result.
        scale_px: feature size of the coarsest octave in texels; each octave halves it.
    """
    h, w = shape
    out = np.zeros(shape, np.float32)
    amplitude, total = 1.0, 0.0
    for i in range(octaves):
        cell = max(2.0, scale_px / 2**i)
        grid = rng.uniform(-1, 1, (int(h / cell) + 2, int(w / cell) + 2)).astype(np.float32)
        out += amplitude * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amplitude
        amplitude *= 0.5
    return np.clip(out / total, -1, 1)


def blocks(
    rng: np.random.Generator,
    shape: tuple[int, int],
    count: int | None = None,
    background: np.ndarray | None = None,
    max_size: float | None = None,
) -> np.ndarray:
    """Random rectangles, triangles and discs of random grey at many scales (corner-rich).

    Shapes are drawn anti-aliased over ``background`` (default: smooth noise); sizes run from
    ``max_size`` (default 1/3 of the image) down to about 12 texels, log-uniformly, so corners
    exist at every viewing distance.
    """
    h, w = shape
    if background is None:
        background = 128 + 50 * smooth_noise(rng, shape, max(h, w) / 3)
    img = background.astype(np.float32, copy=True)
    n = count if count is not None else max(30, int(h * w / 900))
    largest = max_size if max_size is not None else min(h, w) / 3
    sizes = np.exp(rng.uniform(np.log(12), np.log(max(13.0, largest)), n))
    for size in np.sort(sizes)[::-1]:
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        grey = float(rng.uniform(10, 245))
        kind = rng.integers(3)
        if kind == 0:
            half = np.array([size, size * rng.uniform(0.3, 1.0)]) / 2
            box = ((cx, cy), tuple(2 * half), float(rng.uniform(0, 90)))
            pts = cv2.boxPoints(box)
            cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], grey, cv2.LINE_AA, 4)
        elif kind == 1:
            pts = np.array([cx, cy]) + rng.uniform(-size / 2, size / 2, (3, 2))
            cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], grey, cv2.LINE_AA, 4)
        else:
            center = (int(cx * 16), int(cy * 16))
            cv2.circle(img, center, int(size * 8), grey, -1, cv2.LINE_AA, 4)
    return img


def collage(
    photos: list[np.ndarray], rng: np.random.Generator, shape: tuple[int, int]
) -> np.ndarray:
    """A facade-like collage: photo crops of random sizes on a blocks background, framed.

    Falls back to :func:`blocks` when there are no photos.
    """
    h, w = shape
    img = blocks(rng, shape)
    if not photos:
        return img
    y = 0
    while y < h:
        row_h = int(rng.integers(max(8, h // 5), max(9, h // 2)))
        x = int(rng.integers(0, max(1, w // 10)))
        while x < w:
            tile_w = int(rng.integers(max(8, w // 8), max(9, w // 3)))
            gap = int(rng.integers(4, 24))
            y1, x1 = min(h, y + row_h - gap), min(w, x + tile_w)
            if y1 - y > 8 and x1 - x > 8 and rng.uniform() < 0.8:
                img[y:y1, x:x1] = photo_crop(photos, rng, (x1 - x, y1 - y))
                cv2.rectangle(img, (x, y), (x1 - 1, y1 - 1), float(rng.uniform(0, 60)), 2)
            x += tile_w + gap
        y += row_h
    return img


def smooth_paint(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Wall paint: gentle large-scale shading plus a few framed shapes (never textureless)."""
    h, w = shape
    paint = 150 + 35 * smooth_noise(rng, shape, max(h, w) / 2, octaves=3)
    return blocks(rng, shape, count=max(12, int(h * w / 6000)), background=paint)


def foliage(
    rng: np.random.Generator, shape: tuple[int, int], leaf_px: float = 6.0, period_px: int = 40
) -> np.ndarray:
    """Dense, self-similar leaves: a random leaf tile repeated every ``period_px`` texels.

    The tile layers random blobs from clumps (3x ``leaf_px``) down to single leaves: each
    layer thresholds band-limited noise (white noise blurred, periodically, to the blob size)
    and has its own brightness field, so blobs overlap with strong contrast and dark gaps.
    Repeating the tile makes ORB descriptors recur every period, which is what makes real
    hedges and ivy match wrongly; a slow brightness drift over the whole surface varies the
    tile brightness a little without changing the descriptors (ORB compares intensities).
    """
    h, w = shape
    tile_shape = (period_px, period_px)
    tile = (30 + 20 * _periodic_noise(rng, tile_shape, leaf_px * 2)).astype(np.float32)
    for layer, size in enumerate((3.0 * leaf_px, 1.5 * leaf_px, leaf_px, leaf_px)):
        field = _periodic_noise(rng, tile_shape, size / 3.0)
        blobs = field > np.quantile(field, 0.5 if layer == 0 else 0.6)
        shade = 135 + 160 * _periodic_noise(rng, tile_shape, size / 2.0)
        tile = np.where(blobs, shade, tile).astype(np.float32)
    tile = np.clip(tile, 0, 255)
    tile = cv2.GaussianBlur(np.pad(tile, 4, mode="wrap"), (0, 0), 0.6)[4:-4, 4:-4]  # soft outlines
    img = np.tile(tile, (h // period_px + 1, w // period_px + 1))[:h, :w]
    drift = 1.0 + 0.2 * smooth_noise(rng, shape, 20 * period_px, octaves=2)
    return np.clip(img * drift, 0, 255).astype(np.float32)


def _periodic_noise(
    rng: np.random.Generator, shape: tuple[int, int], sigma_px: float
) -> np.ndarray:
    """White noise blurred with periodic borders and scaled to about [-1, 1]: it tiles seamlessly."""
    pad = int(3 * sigma_px) + 1
    noise = np.pad(rng.normal(size=shape).astype(np.float32), pad, mode="wrap")
    blurred = cv2.GaussianBlur(noise, (0, 0), sigma_px)[pad:-pad, pad:-pad]
    return blurred / (3 * blurred.std() + 1e-6)


def checker_tiles(
    rng: np.random.Generator, shape: tuple[int, int], period_px: int = 8
) -> np.ndarray:
    """Fine two-tone tiles with grout lines, repeated exactly (a tiled floor or wall)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    half = period_px // 2
    dark, light = rng.uniform(20, 90), rng.uniform(160, 235)
    img = np.where(((xx // half) + (yy // half)) % 2 == 0, light, dark).astype(np.float32)
    img[(xx % period_px == 0) | (yy % period_px == 0)] = float(rng.uniform(0, 40))
    return img


def carpet(rng: np.random.Generator, shape: tuple[int, int], motif_px: int = 12) -> np.ndarray:
    """A small random high-contrast motif tiled over the whole image (a patterned carpet)."""
    h, w = shape
    motif = rng.uniform(0, 255, (motif_px // 3, motif_px // 3)).astype(np.float32)
    motif = cv2.resize(motif, (motif_px, motif_px), interpolation=cv2.INTER_NEAREST)
    reps = (h // motif_px + 1, w // motif_px + 1)
    return np.tile(motif, reps)[:h, :w].copy()


def asphalt(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Road surface: low-contrast grain, darker patches and scattered marks (cracks, lids)."""
    h, w = shape
    grain = (95 + 12 * smooth_noise(rng, shape, 64, octaves=5)).astype(np.float32)
    marks = blocks(rng, shape, count=int(h * w / 1500), background=grain, max_size=120)
    return 0.55 * grain + 0.45 * marks  # marks at half contrast: a road is not a poster
