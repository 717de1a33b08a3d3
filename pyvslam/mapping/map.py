"""The map: keyframes and 3-D points. It owns id allocation and every write.

Map points live in flat numpy arrays indexed by point id (position, descriptor, counters), so
the tracker can project all local points at once. A keyframe holds, per keypoint, the id of the
point it observes (-1 for none); that array is the only record of observations, so removing a
point means clearing it from the keyframes that still hold full data. Old keyframes keep only
their pose and their :class:`Landmarks` (``Keyframe.release``), which bounds memory on long runs
and still lets a place be recognized when the camera comes back to it: relocalization and loop
closing match against landmarks, and a point forgotten with its keyframes is revived when it is
seen again (ids are never reused, so its row still holds it).

Everything that changes the map goes through a method of :class:`Map`: new keyframes and
points, triangulated points, poses and points from bundle adjustment, removed observations,
and the tracking counters. Each structural change (anything but the counters) advances
``Map.generation``, so a computation over a snapshot of the map (a bundle-adjustment window)
can tell whether the map moved under it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from itertools import islice

import numpy as np

from ..errors import MapError
from ..geometry import invert, sim3_inverse, sim3_matrix, sim3_parts, transform
from ..types import Keypoints, MapPoints
from .covisibility import CovisibilityGraph, shared_points

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Landmarks:
    """The keypoints of a keyframe that observe map points, and those points in the
    keyframe's own camera frame (so they move with the keyframe when a loop corrects it).

    Attributes:
        point_ids: (M,) int64 the points' ids (a forgotten point's row still holds it).
        descriptors: (M, 32) uint8; octaves: (M,) pyramid levels; uv: (M, 2) undistorted
            pixels, of the keyframe's keypoints.
        p_cam: (M, 3) float64 the points, in the keyframe's camera frame.
    """

    point_ids: np.ndarray
    descriptors: np.ndarray
    octaves: np.ndarray
    uv: np.ndarray
    p_cam: np.ndarray

    def __len__(self) -> int:
        return len(self.point_ids)

    def placed(self, p_cam: np.ndarray) -> Landmarks:
        """The same landmarks with their points at ``p_cam`` (M, 3)."""
        return Landmarks(self.point_ids, self.descriptors, self.octaves, self.uv, p_cam)

    def scaled(self, scale: float) -> Landmarks:
        """The same landmarks after their keyframe's map was scaled by ``scale``."""
        return self.placed(self.p_cam * scale)


class Keyframe:
    """A keyframe: its pose (changed by bundle adjustment) and, while recent, its features.

    Attributes:
        id: keyframe id, increasing in insertion order.
        frame_index: index of the frame in the sequence; timestamp: its time in seconds.
        T_world_cam: (4, 4) float64 pose.
        keypoints: the frame's (filtered) keypoints, or None once released.
        uv: (N, 2) float64 undistorted keypoint pixels, or None once released.
        point_ids: (N,) int64 observed map point per keypoint (-1: none), or None once released.
        archive: its :class:`Landmarks` as they were at the release (None before).
    """

    def __init__(
        self,
        kf_id: int,
        frame_index: int,
        timestamp: float,
        T_world_cam: np.ndarray,
        keypoints: Keypoints,
        uv: np.ndarray,
        point_ids: np.ndarray,
    ) -> None:
        self.id = kf_id
        self.frame_index = frame_index
        self.timestamp = timestamp
        self.T_world_cam = np.array(T_world_cam, dtype=np.float64)
        self.keypoints: Keypoints | None = keypoints
        self.uv: np.ndarray | None = uv
        self.point_ids: np.ndarray | None = point_ids
        self.archive: Landmarks | None = None
        self.culled = False  # redundant: released early (Map.release)

    @property
    def T_cam_world(self) -> np.ndarray:
        return invert(self.T_world_cam)

    @property
    def has_data(self) -> bool:
        return self.point_ids is not None

    def release(self, archive: Landmarks, culled: bool = False) -> None:
        """Drop features and observations; the pose and ``archive`` stay."""
        self.keypoints = self.uv = self.point_ids = None
        self.archive, self.culled = archive, culled


class Map:
    """Keyframes and points of one map (a reinitialization starts a new one).

    Args:
        capacity: initial length of the point arrays (they grow as needed).
        first_keyframe_id: the id of this map's first keyframe; a later map starts where the
            one before it ended, so a keyframe id names one keyframe in the whole run.
    """

    def __init__(self, capacity: int = 4096, first_keyframe_id: int = 0) -> None:
        self.keyframes: list[Keyframe] = []
        self.xyz = np.zeros((capacity, 3))
        self.desc = np.zeros((capacity, 32), np.uint8)
        self.alive = np.zeros(capacity, bool)
        self.n_obs = np.zeros(capacity, np.int32)
        self.visible = np.zeros(capacity, np.int32)
        self.found = np.zeros(capacity, np.int32)
        self.first_kf = np.zeros(capacity, np.int64)
        self.forgotten = np.zeros(capacity, bool)  # orphaned by released keyframes, not culled
        self.generation = 0  # advanced by every write except the tracking counters
        self._size = 0  # ids below this have been handed out
        self._next_kf_id = first_keyframe_id
        self._graph = CovisibilityGraph()
        self._graph_generation = -1  # the generation the graph's weights were computed at

    # ---- points -------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self.alive[: self._size].sum())

    @property
    def next_keyframe_id(self) -> int:
        """The id the next keyframe will get (never one used before)."""
        return self._next_kf_id

    def point_ids(self) -> np.ndarray:
        """(P,) int64 ids of the living points, ascending."""
        return np.flatnonzero(self.alive[: self._size])

    def points(self, ids: np.ndarray) -> MapPoints:
        """A copy of the points ``ids`` for the tracker."""
        ids = np.asarray(ids, np.int64)
        return MapPoints(ids, self.xyz[ids], self.desc[ids])

    def add_points(self, xyz: np.ndarray, desc: np.ndarray, kf_id: int, n_obs: int) -> np.ndarray:
        """Add points; returns their (P,) int64 ids, new ones: an id is never used twice, so an
        id held anywhere names the same point or a dead one (see :meth:`living`)."""
        n = len(xyz)
        if self._size + n > len(self.alive):
            self._grow(max(2 * len(self.alive), self._size + n))
        ids = np.arange(self._size, self._size + n, dtype=np.int64)
        self._size += n
        self.xyz[ids] = xyz
        self.desc[ids] = desc
        self.alive[ids] = True
        self.n_obs[ids] = n_obs
        self.visible[ids] = 1
        self.found[ids] = 1
        self.first_kf[ids] = kf_id
        self.generation += 1
        return ids

    def add_triangulated(
        self,
        kf_a: Keyframe,
        kp_a: np.ndarray,
        kf_b: Keyframe,
        kp_b: np.ndarray,
        xyz: np.ndarray,
    ) -> np.ndarray:
        """New points seen at keypoints ``kp_a`` of ``kf_a`` (whose descriptors they take) and
        ``kp_b`` of ``kf_b``; returns their (P,) ids."""
        ids = self.add_points(xyz, kf_a.keypoints.descriptors[kp_a], kf_a.id, n_obs=2)
        kf_a.point_ids[kp_a] = ids
        kf_b.point_ids[kp_b] = ids
        return ids

    def _grow(self, capacity: int) -> None:
        for name in ("xyz", "desc", "alive", "n_obs", "visible", "found", "first_kf", "forgotten"):
            old = getattr(self, name)
            new = np.zeros((capacity, *old.shape[1:]), old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def count_tracking(self, visible_ids: np.ndarray, found_ids: np.ndarray) -> None:
        """One tracked frame's counters: points it should have seen, and those it found."""
        self.visible[visible_ids] += 1
        self.found[found_ids] += 1

    def remove_points(self, ids: np.ndarray) -> None:
        """Kill points and clear them from every keyframe that still holds observations."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return
        self.alive[ids] = False
        self.generation += 1
        for kf in self.keyframes:
            if kf.has_data:
                kf.point_ids[:] = self.living(kf.point_ids)  # in place: others hold the array

    def living(self, point_ids: np.ndarray) -> np.ndarray:
        """A copy of ``point_ids`` (-1: none) with the ids of dead points set to -1 too."""
        out = np.array(point_ids, np.int64)
        hit = out >= 0
        hit[hit] = ~self.alive[out[hit]]
        out[hit] = -1
        return out

    def revive(self, ids: np.ndarray, xyz: np.ndarray) -> None:
        """Bring forgotten points back at ``xyz`` (P, 3), seen again by a relocalized frame, with
        no observations (its keyframe adds them). The generation stays: a pending window holds
        no dead point and none of its ids or keypoint indices change, so it can still be written."""
        dead = ~self.alive[np.asarray(ids, np.int64)]
        ids = np.asarray(ids, np.int64)[dead]
        self.xyz[ids] = np.asarray(xyz, np.float64)[dead]
        self.alive[ids], self.forgotten[ids], self.n_obs[ids] = True, False, 0
        self.visible[ids] = self.found[ids] = 1

    def fuse(self, kf: Keyframe, kp_index: np.ndarray, ids: np.ndarray, xyz: np.ndarray) -> None:
        """``kf`` sees points ``ids`` (revived at ``xyz`` (P, 3) where forgotten) at keypoints
        ``kp_index``, instead of what it saw there: the two ends of a loop become one map."""
        self.remove_observations(kf, kp_index)  # advances the generation
        self.revive(ids, xyz)
        kf.point_ids[kp_index] = ids
        np.add.at(self.n_obs, ids, 1)

    def remove_observations(self, kf: Keyframe, kp_index: np.ndarray) -> None:
        """Forget that ``kf`` sees the points at keypoints ``kp_index``; orphaned points die."""
        pids = kf.point_ids[kp_index]
        pids = pids[pids >= 0]
        kf.point_ids[kp_index] = -1
        np.subtract.at(self.n_obs, pids, 1)
        self.generation += 1
        self.remove_points(pids[self.n_obs[pids] <= 0])

    # ---- bundle adjustment, loop and merge results ---------------------------------------
    def apply_adjustment(
        self,
        generation: int,
        poses: dict[int, np.ndarray],
        point_ids: np.ndarray,
        xyz: np.ndarray,
        outliers: list[tuple[Keyframe, np.ndarray]],
    ) -> None:
        """Write an optimization of a snapshot of this map.

        Args:
            generation: ``Map.generation`` when the snapshot was taken; the map must not have
                changed since (else the ids and keypoint indices below may name other things).
            poses: keyframe id -> new (4, 4) T_world_cam.
            point_ids, xyz: (P,) ids and (P, 3) new positions.
            outliers: (keyframe, keypoint indices) whose observations are removed.
        Raises:
            MapError: the map changed after the snapshot.
        """
        if generation != self.generation:
            raise MapError(
                f"an optimization of map generation {generation} reached the map at generation "
                f"{self.generation}: the map changed while it was optimized"
            )
        by_id = {kf.id: kf for kf in self.keyframes}
        for kf_id, T in poses.items():
            by_id[kf_id].T_world_cam = T
        self.xyz[point_ids] = xyz
        for kf in (by_id[k] for k in poses if by_id[k].archive is not None):  # a global BA's
            kf.archive = kf.archive.placed(
                transform(kf.T_cam_world, self.xyz[kf.archive.point_ids])
            )
        self.generation += 1
        for kf, kp_index in outliers:
            if len(kp_index):
                self.remove_observations(kf, kp_index)

    def correct(self, S_before: dict[int, np.ndarray], S_after: dict[int, np.ndarray]) -> None:
        """Move keyframes from similarities ``S_before`` to ``S_after`` (keyframe id -> (4, 4)
        ``[[s R, t], [0, 1]]``, world from camera), as a closed loop or a merge does.

        A keyframe takes the rigid part of its new similarity; every point (forgotten ones
        too) moves with its first keyframe, and the archived landmarks scale with their own
        keyframe. Keyframes missing from the dicts, and their points, stay where they are.
        """
        ref = self.first_kf[: self._size]
        for kf in [kf for kf in self.keyframes if kf.id in S_after]:
            before, after = S_before[kf.id], S_after[kf.id]
            rows = np.flatnonzero(ref == kf.id)
            self.xyz[rows] = transform(after @ sim3_inverse(before), self.xyz[rows])
            s, R, t = sim3_parts(after)
            kf.T_world_cam = sim3_matrix(1.0, R, t)
            if kf.archive is not None:
                kf.archive = kf.archive.scaled(s / sim3_parts(before)[0])
        self.generation += 1

    def set_keyframe_pose(self, kf: Keyframe, T_world_cam: np.ndarray) -> None:
        """Move one keyframe (its points stay where they are)."""
        kf.T_world_cam = np.array(T_world_cam, dtype=np.float64)
        self.generation += 1

    # ---- keyframes ----------------------------------------------------------------------
    def covisibility(self) -> CovisibilityGraph:
        """The covisibility graph, its weights brought up to date with the observations."""
        if self._graph_generation != self.generation:
            kfs = [kf for kf in self.keyframes if kf.has_data]
            shared = shared_points([kf.point_ids for kf in kfs], self._size)
            self._graph.update([kf.id for kf in kfs], shared)
            self._graph_generation = self.generation
        return self._graph

    def add_keyframe(
        self,
        frame_index: int,
        timestamp: float,
        T_world_cam: np.ndarray,
        keypoints: Keypoints,
        uv: np.ndarray,
        point_ids: np.ndarray,
    ) -> Keyframe:
        """Append a keyframe; its observed points get one more observation each."""
        kf_id = self._next_kf_id
        self._next_kf_id += 1
        kf = Keyframe(kf_id, frame_index, timestamp, T_world_cam, keypoints, uv, point_ids.copy())
        seen = point_ids[point_ids >= 0]
        np.add.at(self.n_obs, seen, 1)
        self.keyframes.append(kf)
        self.generation += 1
        return kf

    def recent_keyframes(self, n: int) -> list[Keyframe]:
        """The last ``n`` keyframes that still hold data, oldest first."""
        return list(islice((kf for kf in reversed(self.keyframes) if kf.has_data), max(n, 0)))[::-1]

    def release_old_keyframes(self, keep: int) -> None:
        """Keep full data for the last ``keep`` keyframes that hold it; release those before."""
        self.covisibility()
        held = [kf for kf in self.keyframes if kf.has_data]
        for kf in held[: max(len(held) - keep, 0)]:
            self.release(kf)

    def release(self, kf: Keyframe, culled: bool = False) -> None:
        """Drop ``kf``'s features and observations (orphaned points stay, as forgotten), not its
        pose and landmarks; ``culled``: as redundant (ORB-SLAM's culling), not as old. Call
        :meth:`covisibility` first: a released keyframe keeps its edges as they were."""
        archive, seen = landmarks(self, kf), kf.point_ids[kf.point_ids >= 0]
        self.remove_observations(kf, np.flatnonzero(kf.point_ids >= 0))
        self.forgotten[seen[~self.alive[seen]]] = True  # orphans: good points out of the local map
        kf.release(archive, culled)

    def surviving_points(self) -> np.ndarray:
        """(N, 3) float64 the living points and those forgotten with old keyframes."""
        n = self._size
        return self.xyz[np.flatnonzero(self.alive[:n] | self.forgotten[:n])].copy()


def local_point_ids(the_map: Map, n_keyframes: int, also: np.ndarray | None = None) -> np.ndarray:
    """(P,) ids of living points seen by the last ``n_keyframes`` keyframes of ``the_map``,
    ascending. ``also``: more point ids to include (-1 entries are ignored), e.g. the last
    frame's."""
    seen = np.zeros(len(the_map.alive), bool)  # marking ids is cheaper than np.unique's sort
    for ids in [kf.point_ids for kf in the_map.recent_keyframes(n_keyframes)] + [also]:
        if ids is not None:
            seen[ids[ids >= 0]] = True
    return np.flatnonzero(seen & the_map.alive)


def landmarks(the_map: Map, kf: Keyframe) -> Landmarks:
    """What ``kf`` sees of ``the_map``: its living observations, or its archive once released."""
    if not kf.has_data:
        return kf.archive if kf.archive is not None else _no_landmarks()
    index = np.flatnonzero(kf.point_ids >= 0)
    ids = kf.point_ids[index]
    keep = the_map.alive[ids]
    index, ids = index[keep], ids[keep]
    kps = kf.keypoints
    p_cam = transform(kf.T_cam_world, the_map.xyz[ids])
    return Landmarks(ids, kps.descriptors[index], kps.octaves[index], kf.uv[index], p_cam)


def _no_landmarks() -> Landmarks:
    return Landmarks(
        np.zeros(0, np.int64),
        np.zeros((0, 32), np.uint8),
        np.zeros(0, np.int64),
        np.zeros((0, 2)),
        np.zeros((0, 3)),
    )
