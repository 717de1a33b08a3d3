"""The first map of a monocular run: two views, matched, their relative pose, and the points.

A monocular camera sees no depth in one frame, so a map starts from two: the first frame is
held as a reference, and each following frame is matched against it until a pair has enough
parallax and enough well-triangulated points
(:func:`~pyvslam.frontend.initializer.initialize_two_view`). The map is scaled so that its
points' median depth is 1 (a monocular map has no scale of its own) and placed at an anchor:
the origin for the first map, the last known pose for a map started after tracking was lost.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .config import VOConfig
from .frontend.initializer import TwoViewResult, initialize_two_view
from .frontend.matching import match_brute_force
from .geometry import fraction, invert
from .mapping.map import Keyframe, Map
from .types import Frame, Keypoints

log = logging.getLogger(__name__)


@dataclass
class _Reference:
    """The first view of a two-view initialization."""

    index: int
    timestamp: float
    keypoints: Keypoints
    uv: np.ndarray


@dataclass(frozen=True)
class NewMap:
    """A map started from two views.

    Attributes:
        map: the new map (two keyframes, the triangulated points, bundle-adjusted).
        first, second: its keyframes (the reference view and the view that completed it).
        n_matches, n_inliers: matches of the pair, and those that became points.
    """

    map: Map
    first: Keyframe
    second: Keyframe
    n_matches: int
    n_inliers: int


class MapInitializer:
    """Waits for a pair of views that can start a map.

    Args:
        K: (3, 3) intrinsics of the undistorted pixels.
        config: the odometry's settings (``init``, ``tracking.max_hamming``).
        seed: the RANSAC sample order (see :class:`~pyvslam.odometry.VisualOdometry`).
    """

    def __init__(self, K: np.ndarray, config: VOConfig, seed: int) -> None:
        self.K = K
        self.config = config
        self.seed = seed
        self.anchor: np.ndarray | None = None  # T_world_cam where a new map starts (None: origin)
        self._reference: _Reference | None = None
        self.maps_started = 0

    def reset(self) -> None:
        """Forget the reference view: the next frame becomes the first view."""
        self._reference = None

    def add(
        self, frame: Frame, kps: Keypoints, uv: np.ndarray, first_keyframe_id: int
    ) -> NewMap | int:
        """Try to start a map with this frame; the new map, else how many matches it had.

        Args:
            frame, kps, uv: the frame, its keypoints and their undistorted pixels.
            first_keyframe_id: the id the new map's first keyframe gets.
        """
        cfg = self.config.init
        ref = self._reference
        if ref is None or frame.index - ref.index > cfg.max_frames_apart:
            self._reference = _Reference(frame.index, frame.timestamp, kps, uv)
            return 0
        if frame.index - ref.index < cfg.min_frames_apart:  # too short a baseline to try
            return 0
        pairs = match_brute_force(
            ref.keypoints.descriptors,
            kps.descriptors,
            ratio=cfg.match_ratio,
            max_hamming=self.config.tracking.max_hamming,
        )
        if len(pairs) < cfg.min_matches:
            self._reference = _Reference(frame.index, frame.timestamp, kps, uv)
            return len(pairs)
        if self._waits(frame.index - ref.index, len(pairs)):
            return len(pairs)
        res = initialize_two_view(ref.uv[pairs[:, 0]], uv[pairs[:, 1]], self.K, cfg, self.seed)
        if not isinstance(res, TwoViewResult):
            log.debug(
                "frame %d: initialization with frame %d rejected: %s",
                frame.index,
                ref.index,
                res.reason,
            )
            return len(pairs)
        self._reference = None
        return self._new_map(ref, frame, kps, uv, pairs, res, first_keyframe_id)

    def _waits(self, frames_apart: int, n_matches: int) -> bool:
        """The first map waits for a wider baseline while its first view is still in sight
        (``init.patient_frames_apart``)."""
        cfg = self.config.init
        return (
            self.maps_started == 0
            and frames_apart < cfg.patient_frames_apart
            and n_matches >= cfg.patient_matches
        )

    def _new_map(self, ref, frame, kps, uv, pairs, res: TwoViewResult, first_id: int) -> NewMap:
        pairs_used = pairs[res.match_index]
        scale = 1.0 / np.median(res.points_cam1[:, 2])  # median depth 1 in a fresh map
        anchor = self.anchor if self.anchor is not None else np.eye(4)
        T_c2c1 = res.T_cam2_cam1.copy()
        T_c2c1[:3, 3] *= scale
        X = res.points_cam1 * scale @ anchor[:3, :3].T + anchor[:3, 3]
        the_map = Map(first_keyframe_id=first_id)
        self.maps_started += 1
        ids = the_map.add_points(X, ref.keypoints.descriptors[pairs_used[:, 0]], first_id, 0)
        pid1 = np.full(len(ref.keypoints), -1, np.int64)
        pid1[pairs_used[:, 0]] = ids
        pid2 = np.full(len(kps), -1, np.int64)
        pid2[pairs_used[:, 1]] = ids
        kf1 = the_map.add_keyframe(ref.index, ref.timestamp, anchor, ref.keypoints, ref.uv, pid1)
        kf2 = the_map.add_keyframe(
            frame.index, frame.timestamp, anchor @ invert(T_c2c1), kps, uv, pid2
        )
        log.info(
            "initialized (%s) on frames %d and %d with %d points",
            res.model,
            ref.index,
            frame.index,
            the_map.n_points,
        )
        return NewMap(the_map, kf1, kf2, len(pairs), len(res.match_index))


def velocity_of(new: NewMap) -> np.ndarray:
    """(4, 4) T_cam_now_cam_prev per frame: the motion between a new map's two views, spread
    over the frames between them (read after the map's bundle adjustment)."""
    gap = max(new.second.frame_index - new.first.frame_index, 1)
    return fraction(new.second.T_cam_world @ new.first.T_world_cam, 1.0 / gap)
