"""Camera paths of the presets, as exact ``T_world_cam`` poses (metres, y down, z forward).

Both paths translate from the first frame on (the odometry initializes from two-view parallax)
and keep the image motion moderate: a few pixels to about 20 pixels between frames.
"""

from __future__ import annotations

import numpy as np

from ...types import Trajectory

START_TIME_S = 1000.0  # first timestamp of every synthetic sequence


def rotation_y(yaw: float) -> np.ndarray:
    """(3, 3) rotation about world y by ``yaw`` radians (positive turns +z towards +x)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(roll: float) -> np.ndarray:
    c, s = np.cos(roll), np.sin(roll)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """(3, 3) camera-to-world rotation whose z axis points from ``eye`` to ``target``.

    The camera's x axis stays horizontal (world y is down), then the image is rolled by
    ``roll`` radians about the optical axis.
    """
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)  # y_down x z gives the camera's right
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1) @ rotation_z(roll)


def _poses(rotations: list[np.ndarray], centres: np.ndarray, fps: float) -> Trajectory:
    T = np.tile(np.eye(4), (len(centres), 1, 1))
    T[:, :3, :3] = np.array(rotations).reshape(-1, 3, 3)
    T[:, :3, 3] = centres
    return Trajectory(START_TIME_S + np.arange(len(centres)) / fps, T)


# Street layout shared by the drive path and the drive scenes.
DRIVE = {
    "fps": 10.0,
    "speed_mps": 2.0,
    "straight_m": 30.0,  # first leg along +z, from z = 0
    "turn_radius_m": 9.5,  # then a 90 degree left turn (towards -x)
    "camera_height_m": 1.6,
}


def drive_centre_heading(arc_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (N, 3) and yaw (N,) after ``arc_m`` metres along the street (straight, turn, straight)."""
    straight, radius = DRIVE["straight_m"], DRIVE["turn_radius_m"]
    turn = radius * np.pi / 2
    arc = np.asarray(arc_m, np.float64)
    phi = np.clip((arc - straight) / radius, 0.0, np.pi / 2)
    after = np.maximum(arc - straight - turn, 0.0)
    x = np.where(arc < straight, 0.0, -radius + radius * np.cos(phi)) - after
    z = np.where(arc < straight, arc, straight + radius * np.sin(phi))
    return np.stack([x, np.zeros_like(x), z], axis=1), -phi


def drive(frames: int) -> Trajectory:
    """A car-like drive at 10 Hz: 30 m straight, a 90 degree left turn, then straight on.

    The camera rides 1.6 m above the road (y = 0 is the camera height; the road is y = 1.6) with
    a small bounce and pitch sway, as a car on a real road.
    """
    fps = DRIVE["fps"]
    t = np.arange(frames) / fps
    centres, yaw = drive_centre_heading(DRIVE["speed_mps"] * t)
    centres[:, 1] = 0.02 * np.sin(2 * np.pi * t / 1.7)  # suspension bounce, metres
    pitch = np.deg2rad(0.4) * np.sin(2 * np.pi * t / 2.3 + 0.7)
    rotations = [rotation_y(a) @ _rotation_x(b) for a, b in zip(yaw, pitch)]
    return _poses(rotations, centres, fps)


def _rotation_x(pitch: float) -> np.ndarray:
    c, s = np.cos(pitch), np.sin(pitch)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def sweep(frames: int) -> Trajectory:
    """A hand-held sweep at 30 Hz across a desk: sideways swings, in-out, bob and a little roll.

    The camera keeps looking at a slowly wandering point beyond the back wall (z = 6 m), so it
    turns less than it moves and rotation always comes with translation; at t = 0 the sideways
    speed is at its maximum (about 1 m/s, 3.5 cm per frame).
    """
    fps = 30.0
    t = np.arange(frames) / fps
    centres = np.stack(
        [
            1.0 * np.sin(2 * np.pi * t / 6.0),
            -0.10 * np.sin(2 * np.pi * t / 4.0 + 0.5),
            0.35 * np.sin(2 * np.pi * t / 9.0),
        ],
        axis=1,
    )
    targets = np.stack(
        [
            0.6 * np.sin(2 * np.pi * t / 13.0 + 1.0),
            0.7 + 0.2 * np.sin(2 * np.pi * t / 7.0),
            np.full_like(t, 6.0),
        ],
        axis=1,
    )
    roll = np.deg2rad(3.0) * np.sin(2 * np.pi * t / 6.0)
    rotations = [look_at(c, g, r) for c, g, r in zip(centres, targets, roll)]
    return _poses(rotations, centres, fps)
