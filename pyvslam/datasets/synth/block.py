"""loop_drive: a car drives once round a city block and on past its start, so a loop closes.

The road's centre line is a rounded rectangle: 30 m along +z from the origin, a left turn of
7 m radius, 20 m along -x, and so on round the block (144 m). At 5 m/s a lap takes 28.8 s; the
drive goes on for 3.2 s more, over the first 16 m again in the same lane and direction.
The camera is KITTI's (rectified, 10 Hz) at 1.6 m above the road.
"""

from __future__ import annotations

import numpy as np

from ...camera import Camera
from ...errors import ConfigError
from ...types import Trajectory
from . import lens, trajectories
from .handheld import euler, poses
from .painter import Painter, facade_line, paint_ground
from .scene import Scene

FPS = 10.0
SPEED_MPS = 5.0
LEGS_M = (30.0, 20.0)  # straight legs along z and along x
RADIUS_M = 7.0  # corner radius = half the road width between the building lines
LAP_M = 2 * sum(LEGS_M) + 2 * np.pi * RADIUS_M
DURATION_S = 32.0
KITTI = (718.856, 718.856, 607.1928, 185.2157, 1241, 376)  # fx fy cx cy width height


def kitti_camera(width: int = 1241, height: int = 376, distortion: float = 0.0) -> Camera:
    """KITTI 00's left grey camera scaled to ``width`` x ``height`` (rectified: no distortion,
    unless ``distortion`` scales freiburg1's lens in)."""
    if width < 16 or height < 16:
        raise ConfigError(f"synth image size must be at least 16x16 pixels, got {width}x{height}")
    fx, fy, cx, cy, w0, h0 = KITTI
    sx, sy = width / w0, height / h0
    dist = tuple(float(distortion) * k for k in lens.FR1_DISTORTION)
    return Camera(
        width, height, fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5, dist
    )


def centre_heading(arc_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (N, 3) and yaw (N,) after ``arc_m`` metres round the block (any number of laps)."""
    arc = np.mod(np.asarray(arc_m, np.float64), LAP_M)
    centre = np.zeros((len(arc), 3))
    yaw = np.zeros(len(arc))
    start, point, heading = 0.0, np.zeros(3), 0.0
    turn = RADIUS_M * np.pi / 2
    for i, leg in enumerate((LEGS_M[0], LEGS_M[1], LEGS_M[0], LEGS_M[1])):
        h = np.array([np.sin(heading), 0.0, np.cos(heading)])
        left = np.array([-np.cos(heading), 0.0, np.sin(heading)])
        on = (arc >= start) & (arc < start + leg)
        centre[on] = point + np.outer(arc[on] - start, h)
        yaw[on] = heading
        point, start = point + leg * h, start + leg
        on = (arc >= start) & ((arc < start + turn) | (i == 3))  # the last turn closes the lap
        turned = heading - (arc[on] - start) / RADIUS_M  # a left turn: the yaw decreases
        pivot = point + RADIUS_M * left
        centre[on] = pivot + RADIUS_M * np.stack(
            [np.cos(turned), np.zeros_like(turned), -np.sin(turned)], axis=1
        )  # pivot - RADIUS_M * left(turned)
        yaw[on] = turned
        start, heading = start + turn, heading - np.pi / 2
        point = pivot + RADIUS_M * np.array([np.cos(heading), 0.0, -np.sin(heading)])
    return centre, yaw


def loop_drive(t: np.ndarray) -> np.ndarray:
    """T_world_cam (N, 4, 4) at times ``t`` (N,) seconds: the drive with a small bounce and sway."""
    t = np.asarray(t, np.float64)
    centre, yaw = centre_heading(SPEED_MPS * t)
    centre[:, 1] = 0.02 * np.sin(2 * np.pi * t / 1.7)
    pitch = np.deg2rad(0.4) * np.sin(2 * np.pi * t / 2.3 + 0.7)
    return poses(euler(yaw, pitch, np.zeros_like(t)), centre)


def block(seed: int, path: Trajectory, photos: list[np.ndarray], detail: float) -> Scene:
    """The block's inner facades, the outer street fronts, the road and parked boxes."""
    p = Painter(seed, photos, detail)
    ground = trajectories.DRIVE["camera_height_m"]
    r, (lz, lx) = RADIUS_M, LEGS_M
    x_in, x_out = -r - lx, -2 * r - lx  # the block's far side, the far road's centre
    paint_ground(p, ground, x_range=(x_out - 25.0, 25.0), z_range=(-r - 25.0, lz + r + 25.0))
    inner = [((-r, 0.0), (0, 1), lz, (-1, 0)), ((-r, lz), (-1, 0), lx, (0, -1))]
    inner += [((x_in, lz), (0, -1), lz, (1, 0)), ((x_in, 0.0), (1, 0), lx, (0, 1))]
    outer_z0, outer_z1, outer_x1, outer_x0 = -2 * r, lz + 2 * r, r, x_out - r
    outer = [
        ((outer_x1, outer_z0), (0, 1), outer_z1 - outer_z0, (1, 0)),
        ((outer_x1, outer_z1), (-1, 0), outer_x1 - outer_x0, (0, 1)),
        ((outer_x0, outer_z1), (0, -1), outer_z1 - outer_z0, (-1, 0)),
        ((outer_x0, outer_z0), (1, 0), outer_x1 - outer_x0, (0, -1)),
    ]
    for i, (start, direction, length, away) in enumerate(inner + outer):
        facade_line(p, 1000 * (i + 1), start, direction, length, away, False)
    rng = p.rng(9000)
    for i in range(12):  # parked boxes by the kerb, on the outer side, away from the corners
        leg = int(rng.integers(4))
        arc = (
            sum((LEGS_M * 2)[:leg])
            + leg * r * np.pi / 2
            + rng.uniform(3.0, (LEGS_M * 2)[leg] - 3.0)
        )
        centre, yaw = centre_heading(np.array([arc]))
        right = np.array([np.cos(yaw[0]), 0.0, -np.sin(yaw[0])])
        base = centre[0] + 4.2 * right + np.array([0.0, ground, 0.0])
        p.box(9100 + 10 * i, "collage", base, (1.8, 1.5, 4.2), 60.0, yaw=float(yaw[0]))
    return p.builder.build()
