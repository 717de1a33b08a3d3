"""Hand-held camera paths in the office room (:mod:`.office`), as functions of time.

Each path maps times (N,) in seconds after the start to exact ``T_world_cam`` (N, 4, 4), so a
rolling shutter or a motion blur can ask for the pose at any instant. World frame as in
:mod:`.trajectories`: metres, y down, the camera at y = 0 on average. The statistics follow the
TUM freiburg1 sequences they imitate (TUM publishes fr1_room: 48.9 s, 0.33 m/s, 29.9 deg/s;
the fr1_rpy clip in shared data: 10 s, 0.09 m/s, 52.6 deg/s).
"""

from __future__ import annotations

import numpy as np

ROOM_S = 49.0  # room_handheld: one lap of the room
ROTATION_S = 10.0  # rotation_handheld
LOOP_LAP_S = 16.0  # loop_room: two laps of this length
LOOP_ROOM_S = 2 * LOOP_LAP_S


def euler(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) camera-to-world rotations R_y(yaw) R_x(pitch) R_z(roll), radians.

    Yaw turns the view (+z) towards +x, pitch tilts it down (towards +y), roll turns the image
    about the optical axis: at all zeros the camera looks along +z with x right and y down.
    """
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    one, zero = np.ones_like(yaw), np.zeros_like(yaw)
    Ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(-1, 3, 3)
    Rx = np.stack([one, zero, zero, zero, cp, sp, zero, -sp, cp], -1).reshape(-1, 3, 3)
    Rz = np.stack([cr, -sr, zero, sr, cr, zero, zero, zero, one], -1).reshape(-1, 3, 3)
    return Ry @ Rx @ Rz


def poses(rotations: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_world_cam from (N, 3, 3) rotations and (N, 3) centres."""
    T = np.tile(np.eye(4), (len(centres), 1, 1))
    T[:, :3, :3] = rotations
    T[:, :3, 3] = centres
    return T


def _waves(t: np.ndarray, terms) -> np.ndarray:
    """Sum of ``amplitude * sin(2 pi t / period + phase)`` over ``terms``."""
    return sum(a * np.sin(2 * np.pi * t / p + ph) for a, p, ph in terms)


def _shake(t: np.ndarray, scale_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Yaw, pitch, roll (radians) of a hand's wobble: a few incommensurate waves per axis."""
    k = np.deg2rad(scale_deg)
    yaw = k * _waves(t, [(1.0, 2.7, 0.3), (0.45, 1.13, 1.9), (0.2, 0.47, 4.0)])
    pitch = k * _waves(t, [(0.8, 3.1, 1.1), (0.4, 0.91, 0.2), (0.2, 0.53, 2.6)])
    roll = k * _waves(t, [(0.6, 3.7, 2.2), (0.3, 1.31, 0.9), (0.15, 0.61, 5.1)])
    return yaw, pitch, roll


def _step_bob(t: np.ndarray) -> np.ndarray:
    """Vertical bob of walking (1.8 steps/s), metres."""
    return 0.012 * np.sin(2 * np.pi * 1.8 * t) + 0.005 * np.sin(2 * np.pi * 0.9 * t + 0.4)


def _ellipse_walk(t, a, b, lap_s, shake_deg) -> np.ndarray:
    """Walk an ellipse (semi-axes ``a`` along x, ``b`` along z, metres) once per ``lap_s``
    seconds, looking outwards at the walls (along the ellipse's normal) with a hand's wobble."""
    phi = 2 * np.pi * t / lap_s - np.pi / 2  # start at (0, -b), walking towards +x
    centres = np.stack([a * np.cos(phi), _step_bob(t), b * np.sin(phi)], axis=1)
    outward = np.arctan2(np.cos(phi) / a, np.sin(phi) / b)  # yaw of the normal (x/a^2, z/b^2)
    yaw, pitch, roll = _shake(t, shake_deg)
    return poses(euler(outward + yaw, pitch + np.deg2rad(6.0), roll), centres)


def room_walk(t: np.ndarray) -> np.ndarray:
    """room_handheld: one lap round the office (about 15.3 m in 49 s), looking at the walls."""
    t = np.asarray(t, np.float64)
    return _ellipse_walk(t, 2.9, 1.95, ROOM_S, 7.3)


def loop_walk(t: np.ndarray) -> np.ndarray:
    """loop_room: two laps of a smaller ellipse (16 s each); the second lap runs 8 cm wider and
    3 cm lower, and the hand's wobble differs, so the same walls are seen twice, not identically."""
    t = np.asarray(t, np.float64)
    grow = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / LOOP_ROOM_S, 0.0, 1.0) * 2)  # 0 -> 1 -> 0
    T = _ellipse_walk(t, 1.3, 0.85, LOOP_LAP_S, 6.0)
    wider = 1.0 + 0.08 * grow / 1.1
    T[:, 0, 3] *= wider
    T[:, 2, 3] *= wider
    T[:, 1, 3] += 0.03 * grow
    return T


def rotation_look(t: np.ndarray) -> np.ndarray:
    """rotation_handheld: standing 1.6 m before the desk wall (+z), 0.6-1.5 m from the desk and
    what is on it (as close as fr1_rpy's desk), turning fast about all three axes (yaw +-21 deg,
    pitch +-12 deg, roll +-15 deg) while the hand drifts a few centimetres."""
    t = np.asarray(t, np.float64)
    centres = np.stack(
        [
            0.035 * np.sin(2 * np.pi * t / 2.9),
            0.02 * np.sin(2 * np.pi * t / 2.1 + 0.8) + 0.2,
            2.4 + 0.035 * np.cos(2 * np.pi * t / 2.9),
        ],
        axis=1,
    )
    yaw = np.deg2rad(_waves(t, [(18.0, 2.3, 0.0), (3.0, 0.83, 1.3)]))
    pitch = np.deg2rad(_waves(t, [(10.0, 1.7, 1.0), (2.5, 0.71, 2.1)]) + 8.0)
    roll = np.deg2rad(_waves(t, [(13.0, 2.9, 2.0), (2.5, 0.97, 0.5)]))
    return poses(euler(yaw, pitch, roll), centres)


def motion_stats(T: np.ndarray, fps: float) -> tuple[float, float]:
    """Mean speed (m/s) and mean rotation rate (deg/s) of poses (N, 4, 4) at ``fps``."""
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    R = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return float(step.mean() * fps), float(np.degrees(np.arccos(cos)).mean() * fps)
