"""Pose of one frame against the local map: prediction, projection search, refinement, PnP.

The tracker sees only the map points it is handed (:class:`~pyvslam.types.MapPoints`) and
never writes into the map: which points were in view and which were found, the counters that
point culling needs, come back in the :class:`TrackResult` for the map to record. It knows
nothing of keyframe selection or the backend.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..config import TrackingConfig
from ..geometry import level_sigma, project_world
from ..types import MapPoints
from .matching import match_brute_force, search_by_projection
from .pose import pnp_ransac, refine_pose
from .rotation import PreviousFrame, rotated_prediction, rotation_between

log = logging.getLogger(__name__)

# When the motion model's prediction finds too few matches (a sudden turn or bump), search once
# more in a radius this many times wider before falling back to PnP from scratch.
WIDEN_SEARCH = 2.5
# Candidate matches, in multiples of min_inliers, that end the search: refinement can reject
# up to half of them as outliers and still keep min_inliers.
ENOUGH_MATCHES = 2
# Lowe's ratio of the PnP fallback's brute-force matches: stricter than tracking.ratio, since
# no predicted position narrows the candidates there.
PNP_MATCH_RATIO = 0.75
# After frames without a pose (a blackout), the first refinement may keep this share of
# min_inliers and still go on: its pose, good though built on few points, lets the tight
# second search find the ones the wide first missed (a prediction carried over several frames
# is rougher). Tracking frame to frame keeps the full bar, or a wrong prediction could pass.
FIRST_PASS_SHARE_AFTER_LOSS = 0.5


def _no_ids() -> np.ndarray:
    return np.zeros(0, np.int64)


@dataclass(frozen=True)
class TrackResult:
    """Outcome of tracking one frame.

    Attributes:
        T_cam_world: (4, 4) estimated pose, or None when tracking failed.
        point_ids: (N,) int64 map point matched (as an inlier) to each keypoint, -1 for none.
        n_matches: matches before refinement; n_inliers: after.
        used_pnp: whether the PnP RANSAC fallback was needed.
        visible_ids, found_ids: map points in view at the final pose, and those of them
            matched as inliers (empty unless the search got that far): the map's counters.
        outlier_idx: (K,) int64 keypoints matched to a map point but rejected by the refinement.
        relocalized: posed from scratch against keyframes the frame resembles, not against
            the local map (set by the odometry's relocalization).
        bridged: posed by its turn from the frame before alone (:meth:`Tracker.bridge`).
    """

    T_cam_world: np.ndarray | None
    point_ids: np.ndarray
    n_matches: int
    n_inliers: int
    used_pnp: bool = False
    visible_ids: np.ndarray = field(default_factory=_no_ids)
    found_ids: np.ndarray = field(default_factory=_no_ids)
    outlier_idx: np.ndarray = field(default_factory=_no_ids)
    relocalized: bool = False
    bridged: bool = False


class Tracker:
    """Tracks frames against a map.

    Args:
        config: search radii, descriptor thresholds, minimum inliers.
        K: (3, 3) intrinsics; size: (width, height) in pixels.
        scale_factor: the pyramid's scale step (a level-l keypoint has sigma scale**l pixels).
        seed: RNG seed of the PnP RANSAC.
    """

    def __init__(
        self,
        config: TrackingConfig,
        K: np.ndarray,
        size: tuple[int, int],
        scale_factor: float,
        seed: int = 0,
    ) -> None:
        self.config = config
        self.K = K
        self.size = size
        self.scale_factor = scale_factor
        self.seed = seed
        # the turn from the frame before found in the last track() (previous, uv, R, n), for
        # bridge() on the same frame: the same matches and RANSAC, not made twice
        self._turn: tuple | None = None

    def track(
        self,
        points: MapPoints,
        uv: np.ndarray,
        desc: np.ndarray,
        octaves: np.ndarray,
        T_pred: np.ndarray | None,
        previous: PreviousFrame | None = None,
        after_loss: bool = False,
    ) -> TrackResult:
        """Pose of a frame whose keypoints are ``uv`` (N, 2) undistorted, ``desc`` (N, 32).

        Args:
            points: the local map points to search for.
            uv, desc, octaves: the frame's keypoints.
            T_pred: (4, 4) predicted T_cam_world (motion model), or None to use PnP only.
            previous: the frame before, for a second prediction from the rotation between
                the two frames when the first finds few points (``rotation_prediction``).
            after_loss: ``T_pred`` was carried over frames that had no pose.
        """
        cfg = self.config
        n = len(uv)
        none = TrackResult(None, np.full(n, -1, np.int64), 0, 0)
        if n < cfg.min_inliers or len(points) < cfg.min_inliers:
            return none
        sigma = level_sigma(octaves, self.scale_factor)
        tree = cKDTree(uv)
        local_ids, xyz, pdesc = points.ids, points.xyz, points.descriptors
        T, pairs, used_pnp = self._first_matches(T_pred, previous, xyz, pdesc, uv, desc, tree)
        n_matches = len(pairs)
        if T is None:
            return TrackResult(None, none.point_ids, n_matches, 0, True)
        T, inl = self._refine(T, xyz[pairs[:, 0]], uv[pairs[:, 1]], sigma[pairs[:, 1]])
        share = FIRST_PASS_SHARE_AFTER_LOSS if after_loss else 1.0
        if inl.sum() < share * cfg.min_inliers:
            return TrackResult(None, none.point_ids, n_matches, int(inl.sum()), used_pnp)
        # Second pass with the refined pose: a tight radius finds the points the first missed.
        pairs = self._search(T, xyz, pdesc, uv, desc, tree, cfg.refine_radius_px)
        if len(pairs) < cfg.min_inliers:
            return TrackResult(None, none.point_ids, n_matches, len(pairs), used_pnp)
        T, inl = self._refine(T, xyz[pairs[:, 0]], uv[pairs[:, 1]], sigma[pairs[:, 1]])
        n_inl = int(inl.sum())
        if after_loss:
            T, pairs, inl, n_inl = self._search_again(
                T, pairs, inl, xyz, pdesc, uv, desc, tree, sigma
            )
        _, in_view = self._in_view(T, xyz)
        seen = (local_ids[in_view], local_ids[pairs[inl, 0]])
        if n_inl < cfg.min_inliers:
            return TrackResult(None, none.point_ids, n_matches, n_inl, used_pnp, *seen)
        point_ids = np.full(n, -1, np.int64)
        point_ids[pairs[inl, 1]] = local_ids[pairs[inl, 0]]
        return TrackResult(
            T, point_ids, n_matches, n_inl, used_pnp, *seen, outlier_idx=pairs[~inl, 1]
        )

    def _first_matches(self, T_pred, previous, xyz, pdesc, uv, desc, tree):
        """(T, pairs, used_pnp): search around the prediction (widening once), around the
        rotation from the frame before when that found few, else PnP."""
        cfg = self.config
        pairs = np.zeros((0, 2), np.int64)
        if T_pred is not None:
            for radius in (cfg.search_radius_px, WIDEN_SEARCH * cfg.search_radius_px):
                pairs = self._search(T_pred, xyz, pdesc, uv, desc, tree, radius)
                if len(pairs) >= ENOUGH_MATCHES * cfg.min_inliers:
                    break
        if len(pairs) < 2 * cfg.min_inliers and previous is not None and cfg.rotation_prediction:
            R, n = rotation_between(
                previous.uv,
                previous.descriptors,
                uv,
                desc,
                self.K,
                cfg.rotation_ransac_px,
                self.seed,
                cfg.min_inliers,
            )
            self._turn = (previous, uv, R, n)
            if R is not None:
                T_rot = rotated_prediction(previous, R)
                found = self._search(T_rot, xyz, pdesc, uv, desc, tree, cfg.search_radius_px)
                log.debug(
                    "rotation prediction: %d matches (motion model: %d)", len(found), len(pairs)
                )
                if len(found) > len(pairs):
                    T_pred, pairs = T_rot, found
        if len(pairs) >= cfg.min_inliers:
            return T_pred, pairs, False
        T, pairs = self._pnp(xyz, pdesc, uv, desc)
        return T, pairs, True

    def _search_again(self, T, pairs, inl, xyz, pdesc, uv, desc, tree, sigma):
        """(T, pairs, inl, n_inl): the tight search and refinement again from the pose just
        refined, while that finds more inliers (``after_loss_passes`` times at most).

        After frames without a pose the prediction was carried blind, and the first refinement
        can settle a few pixels from the pose, where the tight search then finds enough of the
        same points to confirm it; each pass from a better pose finds points the one before
        missed (ORB-SLAM's relocalization, too, searches again once or twice after its PnP).
        """
        n_inl = int(inl.sum())
        for _ in range(self.config.after_loss_passes):
            more = self._search(T, xyz, pdesc, uv, desc, tree, self.config.refine_radius_px)
            if len(more) <= n_inl:
                break
            T_more, inl_more = self._refine(T, xyz[more[:, 0]], uv[more[:, 1]], sigma[more[:, 1]])
            if int(inl_more.sum()) <= n_inl:
                break
            T, pairs, inl, n_inl = T_more, more, inl_more, int(inl_more.sum())
        return T, pairs, inl, n_inl

    def _refine(self, T, X, uv, sigma) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        return refine_pose(T, X, uv, sigma, self.K, cfg.refine_rounds, cfg.refine_iterations)

    def _in_view(self, T: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        proj, z = project_world(T, xyz, self.K)
        w, h = self.size
        ok = (z > 0) & (proj[:, 0] >= 0) & (proj[:, 0] < w) & (proj[:, 1] >= 0) & (proj[:, 1] < h)
        return proj, ok

    def _search(self, T, xyz, pdesc, uv, desc, tree, radius) -> np.ndarray:
        proj, ok = self._in_view(T, xyz)
        idx = np.flatnonzero(ok)
        pairs = search_by_projection(
            proj[idx],
            pdesc[idx],
            radius,
            uv,
            desc,
            self.config.max_hamming,
            self.config.ratio,
            tree,
        )
        pairs[:, 0] = idx[pairs[:, 0]]
        return pairs

    def _pnp(self, xyz, pdesc, uv, desc) -> tuple[np.ndarray | None, np.ndarray]:
        pairs = match_brute_force(
            pdesc, desc, ratio=PNP_MATCH_RATIO, max_hamming=self.config.max_hamming
        )
        if len(pairs) < self.config.min_inliers:
            return None, pairs
        T, inl = pnp_ransac(
            xyz[pairs[:, 0]], uv[pairs[:, 1]], self.K, self.config.pnp_reprojection_px, self.seed
        )
        if T is None or inl.sum() < self.config.min_inliers:
            return None, pairs
        return T, pairs[inl]

    def bridge(
        self, previous: PreviousFrame | None, uv: np.ndarray, desc: np.ndarray
    ) -> TrackResult | None:
        """The frame turned about the previous frame's centre by the rotation its keypoints
        show (``bridge_min_matches`` homography inliers at least), or None. No map point is
        matched: a pose for the frames the map cannot explain while a hand-held camera turns
        away from it and back."""
        cfg = self.config
        if previous is None:
            return None
        # the turn track() found for this frame holds (min_inliers only gated it) unless that
        # gate refused one this would take
        turn = self._turn
        same = turn is not None and turn[0] is previous and turn[1] is uv
        if same and (turn[2] is not None or cfg.bridge_min_matches >= cfg.min_inliers):
            R, n = turn[2], turn[3]
        else:
            R, n = rotation_between(
                previous.uv, previous.descriptors, uv, desc, self.K,
                cfg.rotation_ransac_px, self.seed, cfg.bridge_min_matches,
            )  # fmt: skip
        if R is None or n < cfg.bridge_min_matches:
            return None
        point_ids = np.full(len(uv), -1, np.int64)
        return TrackResult(rotated_prediction(previous, R), point_ids, n, 0, bridged=True)

    def relocalize(
        self, points: MapPoints, uv: np.ndarray, desc: np.ndarray, octaves: np.ndarray
    ) -> TrackResult:
        """Pose from scratch (PnP RANSAC on descriptor matches) against ``points``."""
        return self.track(points, uv, desc, octaves, None)
