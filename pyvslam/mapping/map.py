"""The map: keyframes and 3-D points. It owns id allocation and every mutation.

Map points live in flat numpy arrays indexed by point id (position, descriptor, counters), so
the tracker can project all local points at once. A keyframe holds, per keypoint, the id of the
point it observes (-1 for none); that array is the only record of observations, so removing a
point means clearing it from the keyframes that still hold full data. Old keyframes keep only
their pose (``Keyframe.release``), which bounds memory on long runs.
"""

from __future__ import annotations

import logging

import numpy as np

from ..types import Keypoints

log = logging.getLogger(__name__)


class Keyframe:
    """A keyframe: its pose (changed by bundle adjustment) and, while recent, its features.

    Attributes:
        id: keyframe id, increasing in insertion order.
        frame_index: index of the frame in the sequence; timestamp: its time in seconds.
        T_world_cam: (4, 4) float64 pose.
        keypoints: the frame's (filtered) keypoints, or None once released.
        uv: (N, 2) float64 undistorted keypoint pixels, or None once released.
        point_ids: (N,) int64 observed map point per keypoint (-1: none), or None once released.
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

    @property
    def T_cam_world(self) -> np.ndarray:
        return invert(self.T_world_cam)

    @property
    def has_data(self) -> bool:
        return self.point_ids is not None

    def release(self) -> None:
        """Drop features and observations; only the pose stays."""
        self.keypoints = self.uv = self.point_ids = None


class Map:
    """Keyframes and points of one map (a reinitialization starts a new one)."""

    def __init__(self, capacity: int = 4096) -> None:
        self.keyframes: list[Keyframe] = []
        self.xyz = np.zeros((capacity, 3))
        self.desc = np.zeros((capacity, 32), np.uint8)
        self.alive = np.zeros(capacity, bool)
        self.n_obs = np.zeros(capacity, np.int32)
        self.visible = np.zeros(capacity, np.int32)
        self.found = np.zeros(capacity, np.int32)
        self.first_kf = np.zeros(capacity, np.int64)
        self._size = 0  # ids below this have been used at least once
        self.forgotten: list[np.ndarray] = []  # (P, 3) points orphaned by released keyframes

    # ---- points -------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self.alive[: self._size].sum())

    def point_ids(self) -> np.ndarray:
        """(P,) int64 ids of the living points, ascending."""
        return np.flatnonzero(self.alive[: self._size])

    def add_points(self, xyz: np.ndarray, desc: np.ndarray, kf_id: int, n_obs: int) -> np.ndarray:
        """Add points; returns their (P,) int64 ids (free slots first, lowest first)."""
        n = len(xyz)
        free = np.flatnonzero(~self.alive[: self._size])[:n]
        extra = n - len(free)
        if self._size + extra > len(self.alive):
            self._grow(max(2 * len(self.alive), self._size + extra))
        ids = np.r_[free, np.arange(self._size, self._size + extra)].astype(np.int64)
        self._size += extra
        self.xyz[ids] = xyz
        self.desc[ids] = desc
        self.alive[ids] = True
        self.n_obs[ids] = n_obs
        self.visible[ids] = 1
        self.found[ids] = 1
        self.first_kf[ids] = kf_id
        return ids

    def _grow(self, capacity: int) -> None:
        for name in ("xyz", "desc", "alive", "n_obs", "visible", "found", "first_kf"):
            old = getattr(self, name)
            new = np.zeros((capacity, *old.shape[1:]), old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def remove_points(self, ids: np.ndarray) -> None:
        """Kill points and clear them from every keyframe that still holds observations."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return
        self.alive[ids] = False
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

    def remove_observations(self, kf: Keyframe, kp_index: np.ndarray) -> None:
        """Forget that ``kf`` sees the points at keypoints ``kp_index``; orphaned points die."""
        pids = kf.point_ids[kp_index]
        pids = pids[pids >= 0]
        kf.point_ids[kp_index] = -1
        np.subtract.at(self.n_obs, pids, 1)
        self.remove_points(pids[self.n_obs[pids] <= 0])

    # ---- keyframes ----------------------------------------------------------------------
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
        kf_id = self.keyframes[-1].id + 1 if self.keyframes else 0
        kf = Keyframe(kf_id, frame_index, timestamp, T_world_cam, keypoints, uv, point_ids.copy())
        seen = point_ids[point_ids >= 0]
        np.add.at(self.n_obs, seen, 1)
        self.keyframes.append(kf)
        return kf

    def recent_keyframes(self, n: int) -> list[Keyframe]:
        """The last ``n`` keyframes that still hold data, oldest first."""
        out = [kf for kf in self.keyframes[-n:] if kf.has_data]
        return out

    def local_point_ids(self, n_keyframes: int, also: np.ndarray | None = None) -> np.ndarray:
        """(P,) ids of living points seen by the last ``n_keyframes`` keyframes, ascending.

        ``also``: more point ids to include (-1 entries are ignored), e.g. the last frame's.
        """
        seen = np.zeros(len(self.alive), bool)  # marking ids is cheaper than np.unique's sort
        for ids in [kf.point_ids for kf in self.recent_keyframes(n_keyframes)] + [also]:
            if ids is not None:
                seen[ids[ids >= 0]] = True
        return np.flatnonzero(seen & self.alive)

    def release_old_keyframes(self, keep: int) -> None:
        """Keep full data for the last ``keep`` keyframes; drop it (and orphaned points) before."""
        for kf in self.keyframes[:-keep] if keep > 0 else self.keyframes:
            if not kf.has_data:
                continue
            seen = kf.point_ids[kf.point_ids >= 0]
            self.remove_observations(kf, np.flatnonzero(kf.point_ids >= 0))
            orphans = np.unique(seen[~self.alive[seen]])
            if len(orphans):  # good points, only out of the local map: the results keep them
                self.forgotten.append(self.xyz[orphans].copy())
            kf.release()

    def surviving_points(self) -> np.ndarray:
        """(N, 3) float64 the living points and those forgotten with old keyframes."""
        return np.concatenate([self.xyz[self.point_ids()], *self.forgotten])


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out
