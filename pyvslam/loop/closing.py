"""Place recognition in a run: loop closing, map merging and relocalization against the map.

Every keyframe of every map goes into one keyframe database (:mod:`pyvslam.place.database`)
with its bag-of-words vector. Each new keyframe then asks it three questions, as ORB-SLAM3
does in its loop-closing thread:

1. *A loop?* A keyframe of the same map, far enough back to have drifted (at least
   ``loop.min_keyframes_apart`` keyframes), that looks like this one, consistently over
   consecutive keyframes (:func:`~pyvslam.place.database.check_consistency`).
2. *A merge?* A keyframe of an earlier map (one given up after the camera was lost).
3. Either way the candidate must agree geometrically: descriptor matches between the two
   keyframes' landmarks give 3-D point pairs, a Sim(3) is found from them by RANSAC
   (:func:`~pyvslam.loop.sim3.ransac_sim3_reprojection`, scale free: a monocular map has its
   own). The new keyframe is then tracked against the landmarks of the candidate and its
   covisible keyframes from where that Sim(3) puts it (projection search, pose refinement; PnP
   when the search finds too few), and must find at least ``loop.min_matches`` of them. The
   Sim(3) of the loop takes its rotation and translation from that tracked pose and its scale
   from the depths of the matched points in both maps: a driving camera sees mostly distant
   points, whose 3-D positions fix the Sim(3)'s translation along the view poorly, while their
   pixels fix the tracked pose well.

A lost frame asks a fourth (:meth:`PlaceRecognizer.relocalization_points`): which keyframes of
the current map it resembles, whose landmarks the tracker then tries to pose it against.

What a recognized place does to the map (the pose graph of a loop, the similarity of a merge)
is the atlas's work (:mod:`pyvslam.atlas`); this module only finds places and measures them.
Everything here is deterministic: the same keyframes give the same answers, bit for bit.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import numpy as np

from ..config import VOConfig
from ..frontend.matching import match_brute_force
from ..frontend.tracker import Tracker
from ..geometry import (
    invert,
    rotation_angle_deg,
    sim3_inverse,
    sim3_matrix,
    sim3_parts,
    transform,
)
from ..mapping.map import Keyframe, Landmarks, Map, landmarks
from ..place.database import KeyframeDatabase, check_consistency, loop_candidates
from ..place.database import relocalization_candidates as reloc_candidates
from ..place.vocabulary import BowVector, Vocabulary, default_vocabulary
from ..types import MapPoints
from .sim3 import ransac_sim3_reprojection

log = logging.getLogger(__name__)


# A loop is confirmed by one found again within this many keyframes, whose correction turns
# the map by at most AGREE_DEG more or less, scales it by at most AGREE_SCALE more or less and
# puts the keyframe at most AGREE_DEPTH_SHARE of its median scene depth elsewhere.
CONFIRM_WITHIN_KEYFRAMES = 2
AGREE_DEG = 3.0
AGREE_SCALE = 1.1
AGREE_DEPTH_SHARE = 0.1


def corrections_agree(C1: np.ndarray, C2: np.ndarray, centre: np.ndarray, depth: float) -> bool:
    """Whether two loop corrections (similarities (4, 4) applied to the drifted map) say the
    same: the same turn and scale within AGREE_DEG and AGREE_SCALE, and a camera at ``centre``
    moved to places within AGREE_DEPTH_SHARE of ``depth`` (its median scene depth)."""
    s1, R1, _ = sim3_parts(C1)
    s2, R2, _ = sim3_parts(C2)
    p1 = C1[:3, :3] @ centre + C1[:3, 3]
    p2 = C2[:3, :3] @ centre + C2[:3, 3]
    return (
        rotation_angle_deg(R1 @ R2.T) <= AGREE_DEG
        and abs(np.log(s1 / s2)) <= np.log(AGREE_SCALE)
        and float(np.linalg.norm(p1 - p2)) <= AGREE_DEPTH_SHARE * depth
    )


@cache
def shipped_vocabulary() -> Vocabulary:
    """The shipped vocabulary, loaded once per process (about 1.5 s)."""
    return default_vocabulary()


@dataclass(frozen=True)
class PlaceMatch:
    """A keyframe recognized from a new one, and how the two cameras are related.

    Attributes:
        query: the new keyframe; match: the keyframe it recognized (same map: a loop; an
            earlier map: a merge).
        S_match_query: (4, 4) similarity mapping the query camera's coordinates into the
            match camera's (``p_match = s R p_query + t``, in the match's map units).
        n_matches: descriptor matches between their landmarks; n_inliers: of them, those the
            Sim(3) explains; n_projected: keypoints of the query tracked against the match's
            group (inliers of the pose refinement).
        query_kp, match_ids: (F,) those keypoints of the query, and the ids of the points of
            the match's map they were tracked to (what a loop fuses).
    """

    query: Keyframe
    match: Keyframe
    S_match_query: np.ndarray
    n_matches: int
    n_inliers: int
    n_projected: int
    query_kp: np.ndarray
    match_ids: np.ndarray

    @property
    def S_world_query(self) -> np.ndarray:
        """(4, 4) where the query keyframe is, in the match's world (a similarity)."""
        return self.match.T_world_cam @ self.S_match_query


class PlaceRecognizer:
    """The keyframe database of a run, and the loop / merge / relocalization queries on it.

    Args:
        K: (3, 3) intrinsics of the undistorted pixels.
        config: the odometry's settings (``loop``, ``relocalization``, ``features``).
        size: (width, height) of the images in pixels.
        seed: the seed of the Sim(3) RANSAC and of the PnP.
        vocabulary: the bag-of-words vocabulary (default: the shipped one).
    """

    def __init__(
        self,
        K: np.ndarray,
        config: VOConfig,
        size: tuple[int, int],
        seed: int = 0,
        vocabulary: Vocabulary | None = None,
    ) -> None:
        self.K = K
        self._tracker = Tracker(config.tracking, K, size, config.features.scale_factor, seed)
        self.config = config
        self.seed = seed
        self.vocabulary = vocabulary if vocabulary is not None else shipped_vocabulary()
        self.db = KeyframeDatabase()
        self._map_of: dict[int, Map] = {}  # keyframe id -> its map
        self._keyframe: dict[int, Keyframe] = {}
        self._groups: list = []  # consistency of loop candidates over consecutive keyframes
        self._last_loop = -(10**9)  # id of the keyframe that closed the last loop
        self._joined: list[set[int]] = []  # ids of maps merged into one world
        # a loop waiting for confirmation: (its correction, confirmations so far, keyframe id)
        self._pending: tuple[np.ndarray, int, int] | None = None

    def __len__(self) -> int:
        return len(self.db)

    def bow(self, descriptors: np.ndarray) -> BowVector:
        """The bag-of-words vector of an image's descriptors."""
        return self.vocabulary.transform(descriptors)[0]

    def add(self, kf: Keyframe, the_map: Map) -> None:
        """Index a new keyframe of ``the_map`` (its descriptors, while it still holds them)."""
        self.db.add(kf.id, self.bow(kf.keypoints.descriptors))
        self._map_of[kf.id] = the_map
        self._keyframe[kf.id] = kf

    def neighbours(self, kf_id: int) -> list[tuple[int, int]]:
        """Covisible keyframes of ``kf_id`` in its own map, with their weights."""
        the_map = self._map_of.get(kf_id)
        if the_map is None:
            return []
        graph = the_map.covisibility()
        return [(k, graph.weight(kf_id, k)) for k in graph.neighbours(kf_id)]

    # ---- loops and merges ---------------------------------------------------------------
    def detect(self, kf: Keyframe, the_map: Map) -> PlaceMatch | None:
        """A loop in ``the_map`` or a merge with an earlier map, seen from its new keyframe
        ``kf`` (already :meth:`add`-ed), or None."""
        cfg = self.config.loop
        bow = self.db.bow(kf.id)
        candidates = loop_candidates(self.db, kf.id, bow, self.neighbours)
        far = [k for k, _ in candidates if self._eligible(k, kf, the_map)]
        self._groups, accepted = check_consistency(
            self._groups, far, self.neighbours, cfg.consistency
        )
        for k in accepted:
            match = self.measure(kf, self._keyframe[k])
            if match is None:
                continue
            if self._map_of[k] is the_map:
                if not self._confirmed(match, the_map):
                    return None
                self._last_loop = kf.id
            self._groups, self._pending = [], None
            return match
        return None

    def _confirmed(self, match: PlaceMatch, the_map: Map) -> bool:
        """Whether this loop's correction agrees with the ones measured at the keyframes just
        before (``loop.confirmations`` of them); otherwise it is kept to be confirmed."""
        need = self.config.loop.confirmations
        if need == 0:
            return True
        C = match.S_world_query @ invert(match.query.T_world_cam)
        depth = float(np.median(landmarks(the_map, match.query).p_cam[:, 2]))
        prev = self._pending
        agreed = 0
        if prev is not None and match.query.id - prev[2] <= CONFIRM_WITHIN_KEYFRAMES:
            centre = match.query.T_world_cam[:3, 3]
            if corrections_agree(prev[0], C, centre, depth):
                agreed = prev[1] + 1
        self._pending = (C, agreed, match.query.id)
        log.debug(
            "loop %d -> %d: %d of %d confirmations", match.query.id, match.match.id, agreed, need
        )
        return agreed >= need

    def joined(self, a: Map, b: Map) -> None:
        """Maps ``a`` and ``b`` were merged: one no longer recognizes the other's places as
        a merge."""
        group = {id(a), id(b)}
        for g in [g for g in self._joined if g & group]:
            group |= g
            self._joined.remove(g)
        self._joined.append(group)

    def _eligible(self, k: int, kf: Keyframe, the_map: Map) -> bool:
        cfg = self.config.loop
        other = self._map_of[k]
        if other is not the_map:
            same_world = any(id(other) in g and id(the_map) in g for g in self._joined)
            return cfg.merge and not same_world
        return (
            k <= kf.id - cfg.min_keyframes_apart
            and kf.id - self._last_loop >= cfg.min_keyframes_apart
        )

    def measure(self, query: Keyframe, match: Keyframe) -> PlaceMatch | None:
        """The Sim(3) between two keyframes from their landmarks, checked by projecting the
        match's covisible landmarks into the query; None when they do not agree."""
        cfg = self.config.loop
        a = landmarks(self._map_of[query.id], query)
        b = landmarks(self._map_of[match.id], match)
        pairs = match_brute_force(a.descriptors, b.descriptors, cfg.ratio, cfg.max_hamming)
        if len(pairs) < cfg.min_inliers:
            return None
        scale = self.config.features.scale_factor
        ia, ib = pairs[:, 0], pairs[:, 1]
        est = ransac_sim3_reprojection(
            b.p_cam[ib],
            a.p_cam[ia],
            np.eye(4),
            np.eye(4),
            self.K,
            self.K,
            uv1=b.uv[ib],
            uv2=a.uv[ia],
            sigma2_1=scale ** (2.0 * b.octaves[ib]),
            sigma2_2=scale ** (2.0 * a.octaves[ia]),
            min_inliers=cfg.min_inliers,
            seed=self.seed,
        )
        if est is None:
            return None
        tracked = self._track_query(query, match, match.T_world_cam @ est.matrix)
        if tracked is None:
            return None
        S_world_query, found, query_kp, match_ids = tracked
        scale, R_world_query, _ = sim3_parts(S_world_query)
        if abs(np.log(scale / est.scale)) > np.log(self.config.loop.max_scale_disagreement):
            log.debug(
                "place %d -> %d: scales %.3g and %.3g disagree",
                query.id,
                match.id,
                scale,
                est.scale,
            )
            return None  # the two estimates of the scale: one of them is wrong
        same_map = self._map_of[query.id] is self._map_of[match.id]
        turn = rotation_angle_deg(R_world_query @ query.T_world_cam[:3, :3].T)
        if same_map and turn > cfg.max_turn_deg:
            log.debug(
                "place %d -> %d: the loop would turn it by %.1f deg", query.id, match.id, turn
            )
            return None  # more than the odometry drifts: a look-alike place
        S = sim3_inverse(match.T_world_cam) @ S_world_query
        log.debug(
            "place %d -> %d: %d matches, %d Sim(3) inliers (scale %.3f), %d tracked",
            query.id,
            match.id,
            len(pairs),
            est.n_inliers,
            est.scale,
            found,
        )
        return PlaceMatch(query, match, S, len(pairs), est.n_inliers, found, query_kp, match_ids)

    def _track_query(
        self, query: Keyframe, match: Keyframe, S_guess: np.ndarray
    ) -> tuple[np.ndarray, int, np.ndarray, np.ndarray] | None:
        """The query keyframe tracked against the match's group from ``S_guess`` (its pose in
        the match's world by the Sim(3)): (its similarity S_world_query, points found, the
        keypoints that found them, their ids), or None when fewer than ``loop.min_matches``
        are found."""
        points = self.group_points(match)
        _, R, t = sim3_parts(S_guess)
        T_guess = sim3_matrix(1.0, R, t)  # the camera's rigid pose, its scale taken out
        kps = query.keypoints
        res = self._tracker.track(points, query.uv, kps.descriptors, kps.octaves, invert(T_guess))
        if res.T_cam_world is None or res.n_inliers < self.config.loop.min_matches:
            return None
        # the scale: depths of the points both maps hold, old map's over the current map's
        kp = np.flatnonzero((res.point_ids >= 0) & (query.point_ids >= 0))
        the_map = self._map_of[query.id]
        own = the_map.xyz[query.point_ids[kp]]
        old = points.xyz[np.searchsorted(points.ids, res.point_ids[kp])]
        own_depth = transform(query.T_cam_world, own)[:, 2]
        old_depth = transform(res.T_cam_world, old)[:, 2]
        ok = (own_depth > 0) & (old_depth > 0)
        if ok.sum() < self.config.loop.min_inliers:
            return None
        scale = float(np.median(old_depth[ok] / own_depth[ok]))
        T_wq = invert(res.T_cam_world)
        found = np.flatnonzero(res.point_ids >= 0)
        S_world_query = sim3_matrix(scale, T_wq[:3, :3], T_wq[:3, 3])
        return S_world_query, res.n_inliers, found, res.point_ids[found]

    def group_points(self, kf: Keyframe, n_neighbours: int = 5) -> MapPoints:
        """The landmarks of ``kf`` and its strongest covisible neighbours, in world
        coordinates (each point once, as its first seer placed it)."""
        ids = [kf.id] + [k for k, _ in self.neighbours(kf.id)[:n_neighbours]]
        the_map = self._map_of[kf.id]
        rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for k in ids:
            other = self._keyframe[k]
            marks: Landmarks = landmarks(the_map, other)
            xyz = transform(other.T_world_cam, marks.p_cam)
            for pid, x, d in zip(marks.point_ids.tolist(), xyz, marks.descriptors, strict=True):
                rows.setdefault(pid, (x, d))
        if not rows:
            return MapPoints(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 32), np.uint8))
        order = sorted(rows)
        return MapPoints(
            np.array(order, np.int64),
            np.stack([rows[p][0] for p in order]),
            np.stack([rows[p][1] for p in order]),
        )

    # ---- relocalization -----------------------------------------------------------------
    def relocalization_points(self, descriptors: np.ndarray, the_map: Map) -> list[MapPoints]:
        """For a lost frame: the landmarks (world coordinates) around each keyframe of
        ``the_map`` that its descriptors resemble, best first, at most
        ``relocalization.candidates`` groups."""
        bow = self.bow(descriptors)
        ranked = reloc_candidates(self.db, bow, self.neighbours)
        mine = [k for k, _ in ranked if self._map_of.get(k) is the_map]
        return [
            self.group_points(self._keyframe[k])
            for k in mine[: self.config.relocalization.candidates]
        ]
