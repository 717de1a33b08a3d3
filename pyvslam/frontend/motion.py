"""The motion model: where the camera of the next frame should be.

ORB-SLAM's constant velocity: the motion between the last two tracked frames, applied once
more. While the camera is lost the motion goes on being applied, once per frame, so a car
driving through a few black frames is looked for where it has driven to. The last tracked
frame itself is kept too, for the rotation prediction of a hand-held camera
(:mod:`pyvslam.frontend.rotation`).
"""

from __future__ import annotations

import numpy as np

from ..geometry import invert, orthonormalize
from .rotation import PreviousFrame


class MotionModel:
    """The last tracked pose, the velocity, and the last tracked frame.

    Attributes:
        T_cw_last: (4, 4) T_cam_world of the last tracked frame (or keyframe), None at first.
        velocity: (4, 4) T_cam_now_cam_prev per frame, None before there is one.
        previous: the last tracked frame (its keypoints and pose), None after a jump.
    """

    def __init__(self) -> None:
        self.T_cw_last: np.ndarray | None = None
        self.velocity: np.ndarray | None = None
        self.previous: PreviousFrame | None = None

    def start(self, T_cw: np.ndarray, velocity: np.ndarray | None) -> None:
        """A new map: its newest keyframe's pose and the motion its two views showed."""
        self.T_cw_last, self.velocity, self.previous = T_cw, velocity, None

    def predict(self, frames_lost: int = 0) -> np.ndarray:
        """T_cam_world predicted for the frame after ``frames_lost`` untracked ones."""
        if self.velocity is None:
            return self.T_cw_last
        return np.linalg.matrix_power(self.velocity, frames_lost + 1) @ self.T_cw_last

    def tracked(self, T_cw: np.ndarray, previous: PreviousFrame, new_velocity: bool) -> None:
        """A frame was tracked at ``T_cw``; its motion is the new velocity unless it was
        found after a loss (the motion over the gap says nothing of the motion now)."""
        if new_velocity:
            self.velocity = orthonormalize(T_cw @ invert(self.T_cw_last))
        self.T_cw_last, self.previous = T_cw, previous

    def moved(self, T_cw: np.ndarray, scale: float = 1.0) -> None:
        """The map under the camera was corrected: the last pose is now ``T_cw`` and the
        map's units are ``scale`` times what they were (a loop or a merge)."""
        self.T_cw_last, self.previous = T_cw, None
        if self.velocity is not None and scale != 1.0:
            self.velocity = self.velocity.copy()
            self.velocity[:3, 3] *= scale
