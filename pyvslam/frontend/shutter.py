"""A rolling shutter undone for a turning camera: keypoints moved to where the centre row saw them.

A rolling-shutter sensor reads its rows one after the other: with a readout time ``readout_s``,
row r (of H) is exposed ``(r / (H - 1) - 0.5) * readout_s`` seconds after the frame's timestamp
(the centre row's time). A camera that turns at 30-50 degrees/s, as a hand-held one does, turns
by a quarter to half a degree over a 30 ms readout: the top and the bottom of the image are seen
from directions 4-8 px apart (at 520 px focal length), a skew that no single pose explains. Left
in, it bends the triangulated points and the map's scale drifts.

Over the readout the camera's centre moves a few millimetres, but it turns by a measurable angle,
so the rotation is what is undone. With the camera turning at a constant rate, a static point's
coordinates in the camera evolve as ``X(t + dt) = exp(phi * dt / frame_dt) X(t)``, ``phi`` the
rotation vector of one frame's turn (``R_cur_prev``, which takes the previous frame's camera
coordinates into the current one's). A keypoint seen at row r, ``dt`` after the timestamp, is
therefore rotated by ``exp(-phi * dt / frame_dt)`` into the ray the centre row would have seen.

The turn comes from the motion model while tracking (the turn between the last two frames) and
from the keypoints of the frame before while there is no map yet (:mod:`.rotation`).
"""

from __future__ import annotations

import cv2
import numpy as np


def row_offsets(rows: np.ndarray, height: int, readout_s: float) -> np.ndarray:
    """(N,) seconds from the frame's timestamp (its centre row) to the exposure of each row.

    ``rows`` are the keypoints' rows in the image as recorded (distorted pixels): the sensor
    reads those out, not the undistorted ones.
    """
    return (np.asarray(rows, np.float64) / (height - 1) - 0.5) * readout_s


def unroll(
    uv: np.ndarray,
    rows: np.ndarray,
    K: np.ndarray,
    R_cur_prev: np.ndarray,
    frame_dt: float,
    readout_s: float,
    height: int,
) -> np.ndarray:
    """Undistorted keypoint pixels (N, 2) moved to where the frame's centre row saw them.

    Args:
        uv: (N, 2) undistorted pixels of the keypoints.
        rows: (N,) their rows in the recorded image (distorted pixels).
        K: (3, 3) intrinsics of the undistorted pixels.
        R_cur_prev: (3, 3) the camera's turn over one frame interval (previous frame's camera
            coordinates into the current one's).
        frame_dt: seconds between the two frames whose turn ``R_cur_prev`` is.
        readout_s: seconds from the first row's exposure to the last one's.
        height: image height in pixels.

    Returns:
        (N, 2) float64 pixels; ``uv`` itself (a copy) when the readout or the turn is zero.
    """
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    phi = cv2.Rodrigues(np.asarray(R_cur_prev, np.float64))[0].ravel()
    if readout_s <= 0 or frame_dt <= 0 or len(uv) == 0 or not np.any(phi):
        return uv.copy()
    # the rotation vector undone at each keypoint: -phi times its row's share of the frame
    w = -np.outer(row_offsets(rows, height, readout_s) / frame_dt, phi)  # (N, 3)
    rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T
    rotated = _rotate(rays, w)
    pix = rotated @ K.T
    return pix[:, :2] / pix[:, 2:3]


def _rotate(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Each row of ``v`` (N, 3) rotated by its own rotation vector ``w`` (N, 3) (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1, keepdims=True)
    safe = np.where(theta > 0, theta, 1.0)
    k = w / safe
    cos, sin = np.cos(theta), np.sin(theta)
    dot = np.sum(k * v, axis=1, keepdims=True)
    return v * cos + np.cross(k, v) * sin + k * dot * (1.0 - cos)
