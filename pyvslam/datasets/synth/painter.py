"""Painting scenes: rectangles, boxes, walls and street fronts with seeded textures."""

from __future__ import annotations

import numpy as np

from . import textures as tx
from . import trajectories
from .scene import SceneBuilder


class Painter:
    """Adds rectangles whose textures come from their own seeded generator.

    Each surface draws its texture from ``default_rng([seed, key])`` with a fixed ``key``, so
    a surface looks the same in a preset and in its foliage twin unless its texture is swapped.
    ``detail`` scales every texture's resolution (1 for 640-pixel-wide images; smaller images
    need fewer texels), leaving the geometry as it is.
    """

    def __init__(self, seed: int, photos: list[np.ndarray], detail: float = 1.0) -> None:
        self.builder = SceneBuilder()
        self.seed = seed
        self.photos = photos
        self.detail = detail

    def rng(self, key: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, key])

    def rect(self, key: int, kind: str, corner, edge_u, edge_v, tpm: float) -> None:
        """Add a rectangle with a texture of ``kind`` sized to cover it once at ``tpm``."""
        size = (float(np.linalg.norm(edge_u)), float(np.linalg.norm(edge_v)))
        tpm *= self.detail
        shape = (max(8, int(np.ceil(size[1] * tpm))), max(8, int(np.ceil(size[0] * tpm))))
        image, dense = self.make(kind, self.rng(key), shape)
        index = self.builder.texture(image)
        self.builder.rect(corner, edge_u, edge_v, index, tpm, dense)

    def make(
        self, kind: str, rng: np.random.Generator, shape: tuple[int, int]
    ) -> tuple[np.ndarray, bool]:
        """A texture image of ``kind`` and whether it is dense/repetitive."""
        makers = {
            "collage": (lambda: tx.collage(self.photos, rng, shape), False),
            "blocks": (lambda: tx.blocks(rng, shape), False),
            "paint": (lambda: tx.smooth_paint(rng, shape), False),
            "asphalt": (lambda: tx.asphalt(rng, shape), False),
            "foliage": (lambda: tx.foliage(rng, shape), True),
            "tiles": (lambda: tx.checker_tiles(rng, shape), True),
            "carpet": (lambda: tx.carpet(rng, shape), True),
        }
        make, dense = makers[kind]
        return make(), dense

    def box(self, key: int, kind: str, centre, size, tpm: float, yaw: float = 0.0) -> None:
        """A box standing on its base: four sides and a top (``centre`` is the base centre)."""
        sx, sy, sz = size
        R = trajectories.rotation_y(yaw)
        c = np.asarray(centre, np.float64)
        ex, ez = R @ np.array([sx, 0, 0]), R @ np.array([0, 0, sz])
        down = np.array([0.0, sy, 0.0])
        top = c - down - ex / 2 - ez / 2  # corner on top of the box
        self.rect(key, kind, top, ex, down, tpm)
        self.rect(key + 1, kind, top + ez, ex, down, tpm)
        self.rect(key + 2, kind, top, ez, down, tpm)
        self.rect(key + 3, kind, top + ex, ez, down, tpm)
        self.rect(key + 4, kind, top, ex, ez, tpm)


def wall_along(
    p: Painter, key: int, start, end, ground_y: float, height: float, kind: str, tpm: float
) -> None:
    """A vertical wall standing on ``ground_y`` from ``start`` to ``end`` ((x, z) points)."""
    a = np.array([start[0], ground_y - height, start[1]])
    u = np.array([end[0] - start[0], 0.0, end[1] - start[1]])
    p.rect(key, kind, a, u, np.array([0.0, height, 0.0]), tpm)


def facade_line(p: Painter, key: int, start, direction, length: float, away, foliage: bool) -> None:
    """Building fronts along a street side, in segments of random length, height and setback.

    Args:
        start: (x, z) of the street-side line's start; ``direction`` (x, z) unit along it;
            ``away`` (x, z) unit pointing from the street into the buildings.
        foliage: whether some fronts become ivy/tiles and hedges line the pavement.
    """
    rng = p.rng(key)
    ground = trajectories.DRIVE["camera_height_m"]
    start, direction, away = (np.asarray(v, np.float64) for v in (start, direction, away))
    done, last_setback, i = 0.0, 0.0, 0
    while done < length:
        seg = min(float(rng.uniform(8.0, 18.0)), length - done)
        setback = float(rng.choice([0.0, 0.8, 1.6]))
        height = float(rng.uniform(8.0, 14.0))
        dense_front, leafy, hedge = rng.uniform(size=3)  # drawn always: same layout in both twins
        kind = "collage"
        if foliage and dense_front < 0.6:
            kind = "foliage" if leafy < 0.7 else "tiles"
        a = start + direction * done + away * setback
        b = a + direction * seg
        wall_along(p, key + 10 * i + 1, a, b, ground, height, kind, 50.0)
        if setback != last_setback and i > 0:  # the side wall between two setbacks
            c = start + direction * done + away * last_setback
            wall_along(p, key + 10 * i + 2, c, a, ground, height, "blocks", 50.0)
        if foliage and hedge < 0.8:
            hedge_a = start + direction * (done + 0.5) - away * 0.6
            wall_along(
                p,
                key + 10 * i + 3,
                hedge_a,
                hedge_a + direction * (seg - 1.0),
                ground,
                2.0,
                "foliage",
                50.0,
            )
        done, last_setback, i = done + seg, setback, i + 1


def paint_ground(p: Painter, ground_y: float, x_range, z_range) -> None:
    """The road: one large repeating asphalt texture (its period, 34 m, exceeds any view of it)."""
    rng = p.rng(7)
    side = 2 ** int(
        np.clip(np.round(np.log2(2048 * p.detail)), 6, 11)
    )  # a power of 2 tiles cleanly
    image = tx.asphalt(rng, (side, side))
    index = p.builder.texture(image, wrap=True)
    x0, x1 = x_range
    z0, z1 = z_range
    p.builder.rect(
        (x0, ground_y, z0), (x1 - x0, 0, 0), (0, 0, z1 - z0), index, 60.0 * side / 2048, False
    )
