"""The named synthetic sequences.

* A street drive and a desk sweep, each with and without dense foliage-like texture. The
  ``*_foliage`` variants share the path and the layout of their plain twins; only some surfaces
  change texture (and hedges are added), so a comparison between the two isolates the effect of
  the dense regions.
* Hand-held presets in an office, imitating TUM freiburg1 (its camera, lens distortion and
  motion statistics) with motion blur, a rolling shutter, auto-exposure and sensor noise
  (:mod:`.imaging`), and loops: a room walked round twice, a car driven round a block.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...camera import Camera
from ...errors import ConfigError
from ...types import Trajectory
from . import block, handheld, lens, office, trajectories
from .imaging import HANDHELD, PLAIN, Imaging
from .painter import Painter, facade_line, paint_ground, wall_along
from .scene import Scene

PRESETS: dict[str, str] = {
    "drive": "10 Hz street drive with a 90 degree left turn; photo facades, road, parked boxes; no dense foliage",
    "drive_foliage": "the drive path and street, with hedges and ivy/tile facades of dense repetitive texture",
    "sweep": "30 Hz hand-held sweep over a desk in a room; photo posters, smooth paint, objects",
    "sweep_foliage": "the sweep path and room, with a carpet wall, tiled floor and side wall, and a plant",
    "room_handheld": "30 Hz hand-held walk round an office like TUM fr1_room (49 s, 0.33 m/s, "
    "30 deg/s), fr1's distorted camera, blur, rolling shutter, auto-exposure, noise",
    "rotation_handheld": "30 Hz like TUM fr1_rpy: fast yaw/pitch/roll (50 deg/s) before the "
    "office's desk wall, 0.09 m/s, 10 s; hand-held imaging",
    "loop_drive": "10 Hz KITTI-like drive once round a block and 16 m on, over the start again "
    "(a loop to close); 1241x376",
    "loop_room": "30 Hz hand-held walk of two laps round the office (32 s), the same walls "
    "passed twice; hand-held imaging",
}

DEFAULT_FRAMES = 300


@dataclass(frozen=True)
class Preset:
    """A named sequence.

    Attributes:
        path: frames -> the ground truth at the frame times.
        scene: (seed, path, photos, detail) -> the scene.
        motion: times (N,) seconds after the start -> T_world_cam (N, 4, 4): the continuous
            path that blur and a rolling shutter sample; None for the presets without effects.
        frames: the default number of frames; size: the default (width, height).
        camera: (width, height, distortion scale) -> the camera.
        imaging: the default imaging effects.
    """

    name: str
    fps: float
    path: Callable[[int], Trajectory]
    scene: Callable[[int, Trajectory, list[np.ndarray], float], Scene]
    motion: Callable[[np.ndarray], np.ndarray] | None = None
    frames: int = DEFAULT_FRAMES
    size: tuple[int, int] = (640, 480)
    camera: Callable[[int, int, float], Camera] | None = None
    imaging: Imaging = PLAIN


def pinhole_camera(width: int = 640, height: int = 480) -> Camera:
    """The synthetic pinhole camera: 525 px focal length at 640 px width (about 63 deg wide)."""
    if width < 16 or height < 16:
        raise ConfigError(f"synth image size must be at least 16x16 pixels, got {width}x{height}")
    focal = 525.0 * width / 640.0
    return Camera(width, height, focal, focal, (width - 1) / 2.0, (height - 1) / 2.0)


def _sampled(motion: Callable[[np.ndarray], np.ndarray], fps: float):
    """frames -> Trajectory of ``motion`` at the frame times (the timestamps of the frames)."""

    def path(frames: int) -> Trajectory:
        t = np.arange(frames) / fps
        return Trajectory(trajectories.START_TIME_S + t, motion(t))

    return path


def _continuous(name: str, motion, fps: float, seconds: float, scene, **kwargs) -> Preset:
    return Preset(name, fps, _sampled(motion, fps), scene, motion, round(seconds * fps), **kwargs)


def _handheld(name: str, motion, seconds: float) -> Preset:
    """A 30 Hz walk in the office through freiburg1's camera, with hand-held imaging."""
    return _continuous(
        name, motion, 30.0, seconds, office.office, camera=lens.fr1_camera, imaging=HANDHELD
    )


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
        "room_handheld": _handheld("room_handheld", handheld.room_walk, handheld.ROOM_S),
        "rotation_handheld": _handheld(
            "rotation_handheld", handheld.rotation_look, handheld.ROTATION_S
        ),
        "loop_room": _handheld("loop_room", handheld.loop_walk, handheld.LOOP_ROOM_S),
        "loop_drive": _continuous(
            "loop_drive",
            block.loop_drive,
            block.FPS,
            block.DURATION_S,
            block.block,
            size=(block.KITTI[4], block.KITTI[5]),
            camera=block.kitti_camera,
        ),
    }
    if name not in builders:
        raise ConfigError(f"unknown synth preset {name!r}; allowed: {', '.join(PRESETS)}")
    return builders[name]


def street(
    seed: int, path: Trajectory, photos: list[np.ndarray], detail: float, foliage: bool
) -> Scene:
    """The drive's street: road, facades on both sides of both legs, an end wall, parked boxes."""
    d = trajectories.DRIVE
    p = Painter(seed, photos, detail)
    half = 7.0  # metres from the road centre to the building line
    cross_z = d["straight_m"] + d["turn_radius_m"]  # z of the second leg's centre line
    leg2 = (
        max(0.0, path.positions[:, 0].min() * -1.0) + 40.0
    )  # how far the second leg reaches (x < 0)
    ground = d["camera_height_m"]
    paint_ground(p, ground, x_range=(-leg2 - 20.0, 25.0), z_range=(-20.0, cross_z + 25.0))
    facade_line(p, 1000, (half, -5.0), (0, 1), cross_z + half + 5.0, (1, 0), foliage)
    facade_line(p, 2000, (-half, -5.0), (0, 1), cross_z - half + 5.0, (-1, 0), foliage)
    facade_line(p, 3000, (half, cross_z + half), (-1, 0), half + leg2, (0, 1), foliage)
    facade_line(p, 4000, (-half, cross_z - half), (-1, 0), leg2 - half, (0, -1), foliage)
    wall_along(
        p,
        5000,
        (-leg2, cross_z - half - 2),
        (-leg2, cross_z + half + 2),
        ground,
        12.0,
        "collage",
        30.0,
    )
    wall_along(p, 5001, (-half - 2, -30.0), (half + 2, -30.0), ground, 12.0, "collage", 20.0)
    rng = p.rng(6000)
    for i in range(14):  # parked boxes by the kerb, at random places along both legs
        arc = float(rng.uniform(5.0, d["straight_m"] + leg2 - 20.0))
        centre, yaw = trajectories.drive_centre_heading(np.array([arc]))
        side = rng.choice([-1.0, 1.0]) * 4.2
        right = np.array([np.cos(yaw[0]), 0.0, -np.sin(yaw[0])])
        base = centre[0] + side * right + np.array([0.0, ground, 0.0])
        p.box(6100 + 10 * i, "collage", base, (1.8, 1.5, 4.2), 60.0, yaw=float(yaw[0]))
    return p.builder.build()


def room(
    seed: int, path: Trajectory, photos: list[np.ndarray], detail: float, foliage: bool
) -> Scene:
    """A 5 m x 4.7 m x 2.6 m room with a desk and objects, seen by the sweep."""
    p = Painter(seed, photos, detail)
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
