"""The atlas: every map of a run, the record of every posed frame, and what joins them.

ORB-SLAM3's Atlas in small. A run starts a map when it initializes, and another when it has
been lost for too long; each map has its own monocular scale, so until two maps are joined
their frames are evaluated apart (``VisualOdometry.breaks``). The atlas also applies what the
place recognizer (:mod:`pyvslam.loop.closing`) finds:

- a *loop* (the current map's new keyframe sees a place the same map saw long before): the
  drift between the two is spread over the map by a Sim(3) pose graph over its essential graph
  (:func:`~pyvslam.backend.pose_graph.optimize_pose_graph`), the recognized keyframe held fixed;
- a *merge* (the place was seen by an earlier map): the whole current map is moved, turned and
  scaled into the earlier map's world by the similarity between the two keyframes, and its
  break is marked merged, so the two maps' frames are one trajectory from then on.

A loop's global bundle adjustment follows its pose graph some frames later
(``loop.global_ba_delay_frames``), optimized meanwhile in a helper process
(:mod:`pyvslam.loop.global_ba`), so the tracking does not wait for it.

Frame poses are kept relative to a keyframe (:class:`PoseRecord`), so a correction of the
keyframes carries over to every frame tracked from them.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .backend.pose_graph import optimize_pose_graph, relative_sim3
from .config import VOConfig
from .frontend.tracker import Tracker, TrackResult
from .geometry import sim3_parts
from .loop.closing import PlaceMatch, PlaceRecognizer
from .loop.global_ba import PendingAdjustment, finish_global_adjustment, start_global_adjustment
from .mapping.map import Keyframe, Map
from .types import Keypoints, Trajectory

log = logging.getLogger(__name__)

# Shared points that make a covisibility link an edge of the essential graph (ORB-SLAM: 100).
ESSENTIAL_MIN_WEIGHT = 100


@dataclass(frozen=True)
class Correction:
    """What a loop or merge did to the current map, for the odometry's motion model.

    Attributes:
        kind: "loop" or "merge".
        scale: how much the newest keyframe's neighbourhood was scaled (its velocity scales).
        record: the entry written to ``VisualOdometry.loops`` or ``merges``.
    """

    kind: str
    scale: float
    record: dict


class PoseRecord:
    """Every posed frame of a run, as a pose relative to a keyframe, so that what bundle
    adjustment, loop closing and merging later do to the keyframe carries over to the frames
    tracked from it."""

    def __init__(self) -> None:
        self.keyframes: list[Keyframe] = []  # every keyframe of every map, in order
        self._rows: list[tuple[float, Keyframe, np.ndarray]] = []  # (t, ref kf, T_kf_cam)

    def add_keyframe(self, kf: Keyframe) -> None:
        self.keyframes.append(kf)
        self._rows.append((kf.timestamp, kf, np.eye(4)))

    def add_frame(self, timestamp: float, reference: Keyframe, T_world_cam: np.ndarray) -> None:
        """A frame posed at ``T_world_cam`` (4, 4) while ``reference`` was where it is now."""
        self._rows.append((timestamp, reference, reference.T_cam_world @ T_world_cam))

    def reparent(self, culled: list[Keyframe], the_map: Map) -> int:
        """The frames posed from each culled keyframe of ``the_map`` (and the keyframe itself,
        now none) are posed from the next keyframe that holds data, where they are now, as
        ORB-SLAM's spanning tree gives them a new parent; returns how many were culled."""
        moves = {}  # culled keyframe id -> (new parent, T_new_old)
        for old in culled:
            later = the_map.keyframes[the_map.keyframes.index(old) + 1 :]
            new = next(kf for kf in later if kf.has_data)
            moves[old.id] = (new, new.T_cam_world @ old.T_world_cam)
            self.keyframes.remove(old)
        if moves:  # one pass over every frame's row, however many were culled
            self._rows = [
                (t, moves[kf.id][0], moves[kf.id][1] @ T) if kf.id in moves else (t, kf, T)
                for t, kf, T in self._rows
            ]
        return len(culled)

    def rescale(self, scales: dict[int, float]) -> None:
        """Keyframes (id -> scale) whose surroundings were scaled: so are their frames' offsets."""
        for i, (t, kf, T) in enumerate(self._rows):
            s = scales.get(kf.id)
            if s is not None and s != 1.0:
                T = T.copy()
                T[:3, 3] *= s
                self._rows[i] = (t, kf, T)

    def trajectory(self) -> Trajectory:
        """Every posed frame with its final estimate, in time order.

        Includes the first view of each initialization, which gets its pose (the map's origin)
        only when the second view is accepted, after its own FrameResult said NOT_INITIALIZED.
        """
        if not self._rows:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        rows = sorted(self._rows, key=lambda row: row[0])
        t = np.array([row[0] for row in rows])
        return Trajectory(t, np.stack([kf.T_world_cam @ T_kf_cam for _, kf, T_kf_cam in rows]))

    def keyframe_trajectory(self) -> Trajectory:
        """The poses of all keyframes, in time order."""
        kfs = sorted(self.keyframes, key=lambda kf: kf.timestamp)
        if not kfs:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(
            np.array([kf.timestamp for kf in kfs]), np.stack([kf.T_world_cam for kf in kfs])
        )


class Atlas:
    """The maps of a run (the current one last), their breaks, loops and merges, and the
    place recognizer over all their keyframes.

    Args:
        K: (3, 3) intrinsics of the undistorted pixels.
        config: the odometry's settings (``loop``, ``relocalization``).
        size: (width, height) of the images in pixels.
        seed: the seed of the Sim(3) RANSAC and the PnP.
    """

    def __init__(
        self, K: np.ndarray, config: VOConfig, size: tuple[int, int], seed: int = 0
    ) -> None:
        self.K, self.config, self.size, self.seed = K, config, size, seed
        self.maps: list[Map] = []
        self.poses = PoseRecord()
        self.breaks: list[dict] = []  # {"frame", "reason"} per map given up (+ "merged_at")
        self.loops: list[dict] = []
        self.merges: list[dict] = []
        self.losses: list[dict] = []  # {"frame", "frames", "ended", "at"} per loss of the camera
        self.places: PlaceRecognizer | None = None  # made at the first keyframe
        self.pending: PendingAdjustment | None = None  # a loop's global BA, not written yet
        self._helper = None  # the helper process global BAs go to (a BundleAdjustHelper)

    def index(self, kf: Keyframe, the_map: Map) -> bool:
        """Put a new keyframe of ``the_map`` into the place database (when place recognition
        is on at all: ``loop.enabled`` or ``relocalization.enabled``); True if it went in."""
        cfg = self.config
        if not (cfg.loop.enabled or cfg.relocalization.enabled):
            return False
        if self.places is None:
            self.places = PlaceRecognizer(self.K, cfg, self.size, self.seed)
            self._helper = _global_helper(cfg)  # started now: ready by the first loop
        self.places.add(kf, the_map)
        return True

    def recognize(
        self, kf: Keyframe, the_map: Map, frame_index: int, flush: Callable[[], None]
    ) -> Correction | None:
        """Index the current map's new keyframe and look for a loop or a merge from it; apply
        what is found (after ``flush``, which writes what is pending into the map)."""
        if not self.index(kf, the_map) or not self.config.loop.enabled:
            return None
        match = self.places.detect(kf, the_map)
        if match is None:
            return None
        flush()
        self.land(math.inf, flush)  # an earlier loop's global BA first
        fix = self.apply(match, the_map, frame_index)
        self.land(frame_index, flush)  # at once when loop.global_ba_delay_frames is 0
        return fix

    def land(self, frame_index: float, flush: Callable[[], None], ref: Keyframe | None = None):
        """Write the pending global bundle adjustment into its map when it is due at frame
        ``frame_index`` (after ``flush``, which writes what is pending). Returns the (4, 4)
        correction of keyframe ``ref``'s pose (new times the inverse of old: a pose tracked
        from it follows), the identity without ``ref``; None when nothing was written."""
        pending = self.pending
        if pending is None or frame_index < pending.due:
            return None
        self.pending = None
        flush()
        t0 = time.perf_counter()
        stats, moves = finish_global_adjustment(pending, self.config.backend.helper_timeout_s)
        # the optimization left the monocular scale free and may have moved it: what was
        # tracked from the map's keyframes scales with them
        scale = stats.pop("scale")
        self.poses.rescale(dict.fromkeys((kf.id for kf in pending.the_map.keyframes), scale))
        ms = round((time.perf_counter() - t0) * 1e3, 1)
        pending.record["global_ba"] = {**stats, "scale": round(scale, 6), "ms": ms}
        return moves.get(ref.id, np.eye(4)) if ref is not None else np.eye(4)

    def close(self) -> None:
        """Let go of the global bundle adjustment's helper process (written or not, a pending
        adjustment is dropped: call :meth:`land` first)."""
        if self._helper is not None:
            self._helper.release()
        self._helper = None

    def relocalize(
        self, tracker: Tracker, the_map: Map, kps: Keypoints, uv: np.ndarray
    ) -> TrackResult | None:
        """A lost frame posed against the landmarks of the keyframes of ``the_map`` it looks
        like (``relocalization``); the points it sees, forgotten or not, live again."""
        if not self.config.relocalization.enabled or self.places is None:
            return None
        for points in self.places.relocalization_points(kps.descriptors, the_map):
            res = tracker.relocalize(points, uv, kps.descriptors, kps.octaves)
            if res.T_cam_world is not None:
                seen = res.point_ids[res.point_ids >= 0]
                the_map.revive(seen, points.xyz[np.searchsorted(points.ids, seen)])
                return dataclasses.replace(res, relocalized=True)
        return None

    def end_loss(self, frame_index: int, how: str, n: int) -> None:
        """Record the loss of the ``n`` frames before ``frame_index``, ended there ``how``
        (relocalized, reinitialized, or still lost when the sequence ended)."""
        self.losses.append(
            {"frame": int(frame_index) - n, "frames": int(n), "ended": how, "at": int(frame_index)}
        )

    def start_over(self, frame_index: int, frames_lost: int) -> None:
        """The current map is given up at ``frame_index``, after ``frames_lost`` lost frames:
        a new map will start (with its own scale)."""
        self.breaks.append({"frame": int(frame_index), "reason": f"lost for {frames_lost} frames"})
        self.end_loss(frame_index, "reinitialized", frames_lost)
        log.info("frame %d: lost for %d frames, starting a new map", frame_index, frames_lost)

    def add_map(self, the_map: Map) -> None:
        self.maps.append(the_map)

    def map_number(self, the_map: Map) -> int:
        return next(i for i, m in enumerate(self.maps) if m is the_map)

    def surviving_points(self) -> np.ndarray:
        """(N, 3) every point never culled, of every map (merged maps in their new frame)."""
        return np.concatenate([np.zeros((0, 3)), *[m.surviving_points() for m in self.maps]])

    # ---- corrections --------------------------------------------------------------------
    def apply(self, match: PlaceMatch, the_map: Map, frame_index: int) -> Correction:
        """Apply a recognized place to the current map ``the_map``: a loop or a merge. Its
        record gets ``ms``, the milliseconds the correction took (the tracking waited them)."""
        t0 = time.perf_counter()
        if match.match in the_map.keyframes:
            fix = self._close_loop(match, the_map, frame_index)
        else:
            fix = self._merge(match, the_map, frame_index)
        fix.record["ms"] = round((time.perf_counter() - t0) * 1000.0, 1)
        return fix

    def _close_loop(self, match: PlaceMatch, the_map: Map, frame_index: int) -> Correction:
        kfs = the_map.keyframes
        index = {kf.id: i for i, kf in enumerate(kfs)}
        S0 = np.stack([kf.T_world_cam for kf in kfs])
        q, m = index[match.query.id], index[match.match.id]
        graph = the_map.covisibility()
        edges = [
            (index[a], index[b], relative_sim3(S0[index[a]], S0[index[b]]))
            for a, b in graph.essential_edges(ESSENTIAL_MIN_WEIGHT)
            if a in index and b in index
        ]
        # The starting point: the query and its covisible keyframes where the loop puts them.
        start = S0.copy()
        move = match.S_world_query @ np.linalg.inv(S0[q])
        near = [k for k in [match.query.id, *graph.neighbours(match.query.id)] if k in index]
        for k in near:
            start[index[k]] = move @ S0[index[k]]
        # the loop's links: the recognized keyframe to the query and to each keyframe near it,
        # as the loop places them (ORB-SLAM's loop connections)
        loops = [(m, index[k], relative_sim3(start[m], start[index[k]])) for k in near]
        result = optimize_pose_graph(start, edges, fixed=[m], loop_edges=loops)
        before = {kf.id: S0[i] for i, kf in enumerate(kfs)}
        after = {kf.id: result.S_world_cam[i] for i, kf in enumerate(kfs)}
        the_map.correct(before, after)
        scales = {kf.id: float(s) for kf, s in zip(kfs, result.scales, strict=True)}
        self.poses.rescale(scales)
        graph.add_loop_edge(match.match.id, match.query.id)
        # the query sees the recognized place's points again (fused): the loop holds in the
        # global bundle adjustment and in the local map that tracking goes on with
        old = self.places.group_points(match.match)
        at = np.searchsorted(old.ids, match.match_ids)
        the_map.fuse(match.query, match.query_kp, match.match_ids, old.xyz[at])
        shift = float(np.linalg.norm(result.S_world_cam[q][:3, 3] - S0[q][:3, 3]))
        record = _record(match, frame_index, scales[match.query.id])
        record.update(shift=round(shift, 6), global_ba={})
        loop = self.config.loop
        if loop.global_ba_iterations > 0:  # the recognized keyframe fixed, the scale free
            fixed = {match.match.id}
            due = frame_index + loop.global_ba_delay_frames
            helper = self._helper if loop.global_ba_delay_frames > 0 else None
            self.pending = start_global_adjustment(
                the_map, self.K, self.config, fixed, helper, due, record
            )
        self.loops.append(record)
        log.info(
            "frame %d: loop closed with keyframe %d (frame %d), %d inliers, moved %.3f, scale %.3f",
            frame_index,
            match.match.id,
            match.match.frame_index,
            match.n_inliers,
            shift,
            scales[match.query.id],
        )
        return Correction("loop", scales[match.query.id], record)

    def _merge(self, match: PlaceMatch, the_map: Map, frame_index: int) -> Correction:
        old = next(mp for mp in self.maps if match.match in mp.keyframes)
        S = match.S_world_query @ np.linalg.inv(match.query.T_world_cam)  # current -> old world
        s = sim3_parts(S)[0]
        before = {kf.id: kf.T_world_cam.copy() for kf in the_map.keyframes}
        after = {k: S @ T for k, T in before.items()}
        the_map.correct(before, after)
        self.poses.rescale(dict.fromkeys(before, s))
        joined = self.map_number(old)
        mine = self.map_number(the_map)
        for b in self.breaks[joined:mine]:  # the breaks between the two maps no longer cut
            b.setdefault("merged_at", int(frame_index))
        self.places.joined(old, the_map)
        record = {**_record(match, frame_index, s), "map": mine, "into_map": joined}
        self.merges.append(record)
        log.info(
            "frame %d: map %d merged into map %d at keyframe %d (frame %d), scale %.3f",
            frame_index,
            mine,
            joined,
            match.match.id,
            match.match.frame_index,
            s,
        )
        return Correction("merge", float(s), record)


def _record(match: PlaceMatch, frame_index: int, scale: float) -> dict:
    """What ``run.json`` says of a loop or merge: where, against what, how well, what scale."""
    return {
        "frame": int(frame_index),
        "keyframe": int(match.query.id),
        "matched_keyframe": int(match.match.id),
        "matched_frame": int(match.match.frame_index),
        "inliers": int(match.n_inliers),
        "matches_by_projection": int(match.n_projected),
        "scale": round(float(scale), 6),
    }


def _global_helper(config: VOConfig):
    """The helper process a loop's global BA goes to, acquired (see :meth:`Atlas.close`), or
    None: it is written at once, or the odometry runs single-threaded (as the ablations do)."""
    from .backend.helper import helper_pays, shared_helper

    loop = config.loop
    if not (loop.enabled and loop.global_ba_delay_frames > 0 and loop.global_ba_iterations > 0):
        return None
    if not helper_pays(config):
        return None
    helper = shared_helper("global")
    helper.acquire()
    return helper
