"""The office of the hand-held presets: a 10 m x 8 m x 2.8 m room walked round by the camera.

Walls of posters (photo collages), shapes and paint, each wall in segments of its own texture;
desks, cabinets and boxes along the walls give depth in front of them. No dense/repetitive
texture: these presets are about the camera, not the surfaces.
"""

from __future__ import annotations

import numpy as np

from ...types import Trajectory
from .painter import Painter
from .scene import Scene

X0, X1, Z0, Z1 = -5.0, 5.0, -4.0, 4.0  # walls, metres (world y down, camera at y = 0)
FLOOR, CEILING = 1.3, -1.5
WALL_KINDS = ("collage", "blocks", "collage", "paint")


def office(seed: int, path: Trajectory, photos: list[np.ndarray], detail: float) -> Scene:
    """The office room (the path does not change it)."""
    p = Painter(seed, photos, detail)
    height = FLOOR - CEILING
    corners = [(X0, Z0), (X1, Z0), (X1, Z1), (X0, Z1)]  # walls in order round the room
    for w, (start, end) in enumerate(zip(corners, corners[1:] + corners[:1])):
        a, b = np.array(start), np.array(end)
        parts = 4 if w % 2 == 0 else 3  # segments of about 2.5 m
        for k in range(parts):
            s0, s1 = a + (b - a) * k / parts, a + (b - a) * (k + 1) / parts
            kind = WALL_KINDS[(w + k) % len(WALL_KINDS)]
            p.rect(
                100 + 10 * w + k,
                kind,
                (s0[0], CEILING, s0[1]),
                (s1[0] - s0[0], 0.0, s1[1] - s0[1]),
                (0.0, height, 0.0),
                150.0,
            )
    p.rect(1, "blocks", (X0, FLOOR, Z0), (X1 - X0, 0, 0), (0, 0, Z1 - Z0), 80.0)
    p.rect(2, "paint", (X0, CEILING, Z0), (X1 - X0, 0, 0), (0, 0, Z1 - Z0), 40.0)
    _furniture(p)
    return p.builder.build()


def _furniture(p: Painter) -> None:
    """Desks with things on them, cabinets and boxes, standing along the walls."""
    desk_y = 0.55  # desk top, 0.75 m above the floor
    desks = [  # (centre x, z), (width along x, depth along z), yaw
        ((0.0, 3.45), (2.4, 0.9), 0.0),
        ((-3.0, -3.45), (2.0, 0.9), 0.0),
        ((4.45, 0.5), (1.8, 0.9), np.pi / 2),
        ((-4.45, 1.2), (1.6, 0.9), np.pi / 2),
    ]
    for i, ((x, z), (w, d), yaw) in enumerate(desks):
        p.box(200 + 10 * i, "blocks", (x, FLOOR, z), (w, FLOOR - desk_y, d), 200.0, yaw=yaw)
    things = [  # base centre (x, y, z), size (x, height, z), kind, yaw
        ((0.0, desk_y, 3.6), (0.6, 0.42, 0.06), "collage", 0.0),  # monitor
        ((-0.8, desk_y, 3.3), (0.3, 0.15, 0.25), "blocks", 0.4),  # books
        ((0.9, desk_y, 3.35), (0.3, 0.3, 0.3), "collage", -0.3),  # a box
        ((-3.3, desk_y, -3.5), (0.55, 0.4, 0.06), "collage", 0.0),  # monitor
        ((4.5, desk_y, 0.3), (0.4, 0.35, 0.4), "collage", 0.2),
        ((-4.5, desk_y, 1.5), (0.35, 0.25, 0.3), "blocks", -0.2),
        ((2.8, FLOOR, 3.6), (0.8, 1.8, 0.45), "collage", 0.0),  # cabinets
        ((-2.2, FLOOR, 3.65), (0.6, 1.2, 0.4), "blocks", 0.0),
        ((4.6, FLOOR, -2.6), (0.45, 1.5, 0.9), "collage", 0.0),
        ((-4.6, FLOOR, -1.8), (0.45, 1.0, 0.8), "blocks", 0.0),
        ((1.5, FLOOR, -3.6), (1.0, 0.9, 0.5), "collage", 0.0),
        ((3.9, FLOOR, 3.4), (0.5, 0.5, 0.5), "blocks", 0.5),  # boxes on the floor
        ((-3.9, FLOOR, 3.3), (0.6, 0.4, 0.5), "collage", -0.4),
    ]
    for i, (base, size, kind, yaw) in enumerate(things):
        p.box(300 + 10 * i, kind, base, size, 300.0, yaw=yaw)
