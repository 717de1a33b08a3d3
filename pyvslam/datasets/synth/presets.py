"""The named synthetic sequences: a street drive and a desk sweep, each with and without dense
foliage-like texture. The ``*_foliage`` variants share the path and the layout of their plain
twins; only some surfaces change texture (and hedges are added), so a comparison between the
two isolates the effect of the dense regions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ...types import Trajectory
from . import textures as tx
from . import trajectories
from .scene import Scene, SceneBuilder

PRESETS: dict[str, str] = {
    "drive": "10 Hz street drive with a 90 degree left turn; photo facades, road, parked boxes; no dense foliage",
    "drive_foliage": "the drive path and street, with hedges and ivy/tile facades of dense repetitive texture",
    "sweep": "30 Hz hand-held sweep over a desk in a room; photo posters, smooth paint, objects",
    "sweep_foliage": "the sweep path and room, with a carpet wall, tiled floor and side wall, and a plant",
}

DEFAULT_FRAMES = 300


@dataclass(frozen=True)
class Preset:
    name: str
    fps: float
    path: Callable[[int], Trajectory]
    scene: Callable[[int, Trajectory, list[np.ndarray], float], Scene]  # seed, path, photos, detail


def get_preset(name: str) -> Preset:
    """The preset called ``name``, or ConfigError listing the allowed names."""
    builders = {
        "drive": Preset(
            "drive",
            trajectories.DRIVE["fps"],
            trajectories.drive,
            lambda s, t, p, d: street(s, t, p, d, False),
        ),
        "drive_foliage": Preset(
            "drive_foliage",
            trajectories.DRIVE["fps"],
            trajectories.drive,
            lambda s, t, p, d: street(s, t, p, d, True),
        ),
        "sweep": Preset(
            "sweep", 30.0, trajectories.sweep, lambda s, t, p, d: room(s, t, p, d, False)
        ),
        "sweep_foliage": Preset(
            "sweep_foliage", 30.0, trajectories.sweep, lambda s, t, p, d: room(s, t, p, d, True)
        ),
    }
    if name not in builders:
        raise ConfigError(f"unknown synth preset {name!r}; allowed: {', '.join(PRESETS)}")
    return builders[name]


class _Painter:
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


def _wall_along(
    p: _Painter, key: int, start, end, ground_y: float, height: float, kind: str, tpm: float
) -> None:
    """A vertical wall standing on ``ground_y`` from ``start`` to ``end`` ((x, z) points)."""
    a = np.array([start[0], ground_y - height, start[1]])
    u = np.array([end[0] - start[0], 0.0, end[1] - start[1]])
    p.rect(key, kind, a, u, np.array([0.0, height, 0.0]), tpm)


def _facade_line(
    p: _Painter, key: int, start, direction, length: float, away, foliage: bool
) -> None:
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
        _wall_along(p, key + 10 * i + 1, a, b, ground, height, kind, 50.0)
        if setback != last_setback and i > 0:  # the side wall between two setbacks
            c = start + direction * done + away * last_setback
            _wall_along(p, key + 10 * i + 2, c, a, ground, height, "blocks", 50.0)
        if foliage and hedge < 0.8:
            hedge_a = start + direction * (done + 0.5) - away * 0.6
            _wall_along(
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


def street(
    seed: int, path: Trajectory, photos: list[np.ndarray], detail: float, foliage: bool
) -> Scene:
    """The drive's street: road, facades on both sides of both legs, an end wall, parked boxes."""
    d = trajectories.DRIVE
    p = _Painter(seed, photos, detail)
    half = 7.0  # metres from the road centre to the building line
    cross_z = d["straight_m"] + d["turn_radius_m"]  # z of the second leg's centre line
    leg2 = (
        max(0.0, path.positions[:, 0].min() * -1.0) + 40.0
    )  # how far the second leg reaches (x < 0)
    ground = d["camera_height_m"]
    _ground(p, ground, x_range=(-leg2 - 20.0, 25.0), z_range=(-20.0, cross_z + 25.0))
    _facade_line(p, 1000, (half, -5.0), (0, 1), cross_z + half + 5.0, (1, 0), foliage)
    _facade_line(p, 2000, (-half, -5.0), (0, 1), cross_z - half + 5.0, (-1, 0), foliage)
    _facade_line(p, 3000, (half, cross_z + half), (-1, 0), half + leg2, (0, 1), foliage)
    _facade_line(p, 4000, (-half, cross_z - half), (-1, 0), leg2 - half, (0, -1), foliage)
    _wall_along(
        p,
        5000,
        (-leg2, cross_z - half - 2),
        (-leg2, cross_z + half + 2),
        ground,
        12.0,
        "collage",
        30.0,
    )
    _wall_along(p, 5001, (-half - 2, -30.0), (half + 2, -30.0), ground, 12.0, "collage", 20.0)
    rng = p.rng(6000)
    for i in range(14):  # parked boxes by the kerb, at random places along both legs
        arc = float(rng.uniform(5.0, d["straight_m"] + leg2 - 20.0))
        centre, yaw = trajectories.drive_centre_heading(np.array([arc]))
        side = rng.choice([-1.0, 1.0]) * 4.2
        right = np.array([np.cos(yaw[0]), 0.0, -np.sin(yaw[0])])
        base = centre[0] + side * right + np.array([0.0, ground, 0.0])
        p.box(6100 + 10 * i, "collage", base, (1.8, 1.5, 4.2), 60.0, yaw=float(yaw[0]))
    return p.builder.build()


def _ground(p: _Painter, ground_y: float, x_range, z_range) -> None:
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


def room(
    seed: int, path: Trajectory, photos: list[np.ndarray], detail: float, foliage: bool
) -> Scene:
    """A 5 m x 4.7 m x 2.6 m room with a desk and objects, seen by the sweep."""
    p = _Painter(seed, photos, detail)
    floor, ceiling = 1.25, -1.35  # world y of the floor and the ceiling (camera at y = 0)
    x0, x1, z0, z1 = -2.5, 2.5, -1.5, 3.2
    height = floor - ceiling
    back = "carpet" if foliage else "collage"
    # back wall: left half posters, right half (carpet in the foliage twin)
    p.rect(1, "collage", (x0, ceiling, z1), (2.3, 0, 0), (0, height, 0), 160.0)
    p.rect(2, back, (x0 + 2.3, ceiling, z1), (x1 - x0 - 2.3, 0, 0), (0, height, 0), 160.0)
    p.rect(
        3,
        "tiles" if foliage else "paint",
        (x0, ceiling, z0),
        (0, 0, z1 - z0),
        (0, height, 0),
        120.0,
    )
    p.rect(4, "paint", (x1, ceiling, z1), (0, 0, z0 - z1), (0, height, 0), 120.0)
    p.rect(5, "paint", (x0, ceiling, z0), (x1 - x0, 0, 0), (0, height, 0), 60.0)
    p.rect(
        6,
        "tiles" if foliage else "blocks",
        (x0, floor, z0),
        (x1 - x0, 0, 0),
        (0, 0, z1 - z0),
        120.0,
    )
    p.rect(7, "paint", (x0, ceiling, z0), (x1 - x0, 0, 0), (0, 0, z1 - z0), 60.0)
    desk_y, desk_z0, desk_z1 = 0.5, 1.9, 2.9
    p.rect(10, "blocks", (-1.2, desk_y, desk_z0), (2.4, 0, 0), (0, 0, desk_z1 - desk_z0), 300.0)
    p.rect(11, "blocks", (-1.2, desk_y, desk_z0), (2.4, 0, 0), (0, floor - desk_y, 0), 200.0)
    p.box(20, "collage", (0.0, desk_y, 2.65), (0.62, 0.42, 0.06), 400.0)  # a monitor
    p.box(30, "blocks", (-0.75, desk_y, 2.3), (0.3, 0.12, 0.22), 500.0, yaw=0.3)  # books
    p.box(40, "collage", (0.75, desk_y, 2.25), (0.25, 0.25, 0.25), 500.0, yaw=-0.4)  # a box
    p.box(50, "blocks", (-1.9, floor, 2.6), (0.5, 1.1, 0.45), 200.0)  # a cabinet
    if foliage:
        p.box(60, "foliage", (1.0, desk_y, 2.65), (0.35, 0.45, 0.35), 400.0)  # a plant
        p.rect(
            61, "foliage", (-2.45, floor - 1.4, 0.8), (0, 0, 1.2), (0, 1.4, 0), 250.0
        )  # a tall plant
    return p.builder.build()
