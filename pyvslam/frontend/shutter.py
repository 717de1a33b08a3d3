"""A rolling shutter undone for a turning camera: keypoints moved to where the centre row saw them.

A rolling-shutter sensor reads its rows one after the other: with a readout time ``readout_s``,
row r (of H) is exposed ``(r / (H - 1) - 0.5) * readout_s`` seconds after the frame's timestamp
(the centre row's time). A camera that turns at 30-50 degrees/s, as a hand-held one does, turns
by 0.9-1.5 degrees over a 30 ms readout: the top and the bottom of the image are seen from
directions 8-14 px apart (at 520 px focal length), a skew that no single pose explains. Left in,
it bends the triangulated points and the map's scale drifts.

Over the readout the camera's centre moves a few millimetres, but it turns by a measurable angle,
so the rotation is what is undone. With the camera turning at a constant rate, a static point's
coordinates in the camera evolve as ``X(t + dt) = exp(phi * dt / frame_dt) X(t)``, ``phi`` the
rotation vector of one frame's turn (``R_cur_prev``, which takes the previous frame's camera
coordinates into the current one's). A keypoint seen at row r, ``dt`` after the timestamp, is
therefore rotated by ``exp(-phi * dt / frame_dt)`` into the ray the centre row would have seen.

The turn over one frame comes from the keypoints of the frame and of the one before
(:func:`~.rotation.turn_near`), from the motion model only when they give none.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera
from ..config import TrackingConfig
from ..types import Keypoints
from .rotation import turn_near

# The turn between two frames: at most this many keypoints of the frame before, each looked for
# this far from where the last turn takes it (a hand-held camera's turn rate changes by well
# under 3 degrees, 30 px, from one frame to the next)
TURN_SAMPLE = 700
TURN_RADIUS_PX = 30.0


class RollingShutter:
    """One camera's rolling shutter, undone frame by frame.

    The turn since the frame before is found from the two frames' keypoints alone
    (:func:`~.rotation.turn_near`), not from the tracked poses: a pose that a wrongly unrolled
    frame pulls off would unroll the next frame worse, and the error would grow frame by frame
    (it did: turn rates of +-5 degrees a frame, alternating, where the camera turned 1).

    Args:
        K: (3, 3) intrinsics of the undistorted pixels; height: image height in pixels.
        readout_s: seconds from the first row's exposure to the last one's.
        ransac_px, min_inliers, seed: the turn's homography RANSAC (:func:`~.rotation.turn_near`).
    """

    def __init__(
        self,
        K: np.ndarray,
        height: int,
        readout_s: float,
        ransac_px: float,
        min_inliers: int,
        seed: int,
    ) -> None:
        self.K, self.height, self.readout_s = K, height, readout_s
        self.ransac_px, self.min_inliers, self.seed = ransac_px, min_inliers, seed
        # the frame before: index, timestamp, pixels as detected, descriptors, its turn
        self._before: tuple[int, float, np.ndarray, np.ndarray, np.ndarray] | None = None

    @classmethod
    def of(cls, camera: Camera, config: TrackingConfig, seed: int) -> RollingShutter | None:
        """The rolling shutter of ``camera`` (its ``readout_s``, or ``config.readout_s`` when
        that is not negative), or None for a global shutter: nothing to undo."""
        readout = camera.readout_s if config.readout_s < 0 else config.readout_s
        if readout <= 0:
            return None
        return cls(
            camera.K, camera.height, readout, config.rotation_ransac_px, config.min_inliers, seed
        )

    def undo(
        self,
        index: int,
        timestamp: float,
        kps: Keypoints,
        uv: np.ndarray,
        velocity: np.ndarray | None = None,
    ) -> np.ndarray:
        """A frame's keypoint pixels (N, 2) as its centre row saw them.

        Args:
            index, timestamp: the frame's; frames come in order.
            kps: its keypoints (rows as recorded, descriptors); uv: (N, 2) their undistorted
                pixels.
            velocity: (4, 4) the motion model's T_cam_now_cam_prev, whose turn is used when the
                keypoints give none; None: then the pixels stay as detected.
        """
        R, before = None, self._before
        if before is not None and before[0] == index - 1 and len(uv):
            _, _, uv_a, desc_a, guess = before
            take = np.linspace(0, len(uv_a) - 1, min(len(uv_a), TURN_SAMPLE)).astype(np.int64)
            R, _ = turn_near(
                uv_a[take],
                desc_a[take],
                uv,
                kps.descriptors,
                self.K,
                guess,
                TURN_RADIUS_PX,
                self.ransac_px,
                self.seed,
                self.min_inliers,
            )
        self._before = (index, timestamp, uv, kps.descriptors, np.eye(3) if R is None else R)
        if R is None and velocity is not None:
            R = velocity[:3, :3]
        if R is None or before is None:
            return uv
        frame_dt = (timestamp - before[1]) / max(index - before[0], 1)
        rows = kps.points_xy[:, 1]
        return unroll(uv, rows, self.K, R, frame_dt, self.readout_s, self.height)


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
