"""Keyframe selection and the culling of young map points (ORB-SLAM's rules, for one thread)."""

from __future__ import annotations

import numpy as np

from ..config import MappingConfig
from .map import Keyframe, Map

# ORB-SLAM's MapPointCulling: a new point is on probation for its first 3 keyframes, and must
# be seen by a third keyframe (beyond the two that triangulated it) within 2 keyframes.
PROBATION_KEYFRAMES = 3
CONFIRM_WITHIN = 2


def reference_tracked(the_map: Map, kf: Keyframe, min_obs: int = 2) -> int:
    """How many living points of ``kf`` are seen by at least ``min_obs`` keyframes."""
    if not kf.has_data:
        return 0
    ids = kf.point_ids[kf.point_ids >= 0]
    ids = ids[the_map.alive[ids]]
    return int((the_map.n_obs[ids] >= min_obs).sum())


def need_keyframe(
    n_inliers: int, n_ref_tracked: int, frames_since: int, config: MappingConfig
) -> bool:
    """ORB-SLAM's test: enough frames passed and the frame tracks clearly fewer points.

    Args:
        n_inliers: points tracked in the current frame.
        n_ref_tracked: points of the reference keyframe (see :func:`reference_tracked`).
        frames_since: frames since the last keyframe; negative just after a frame found again
            (``relocalized_pause_frames``): then only a frame tracking too few points is one.
    """
    if frames_since < 0:
        return n_inliers < config.keyframe_min_inliers
    if frames_since < config.keyframe_min_frames:
        return False
    if frames_since >= config.keyframe_max_frames:
        return True
    return (
        n_inliers < config.keyframe_tracked_ratio * n_ref_tracked
        or n_inliers < config.keyframe_min_inliers
    )


def cull_recent_points(the_map: Map, kf_id: int, config: MappingConfig) -> int:
    """Remove young points that tracking rarely finds, or that no third keyframe confirmed.

    A point made within the last ``PROBATION_KEYFRAMES`` keyframes dies when found in fewer
    than ``cull_found_ratio`` of the frames that should have seen it, or, two keyframes after its
    creation, when it is still seen by only the two that made it. Returns how many were removed.
    """
    ids = the_map.point_ids()
    age = kf_id - the_map.first_kf[ids]
    young = ids[age <= PROBATION_KEYFRAMES]
    age = kf_id - the_map.first_kf[young]
    ratio = the_map.found[young] / np.maximum(the_map.visible[young], 1)
    bad = (ratio < config.cull_found_ratio) | (
        (age >= CONFIRM_WITHIN) & (the_map.n_obs[young] <= 2)
    )
    the_map.remove_points(young[bad])
    return int(bad.sum())


def triangulation_partners(the_map: Map, n: int) -> list[Keyframe]:
    """Up to ``n`` earlier keyframes at growing distances back (1, 2, 4, 8, ...): the near ones
    share most points, the far ones give the parallax that forward motion lacks."""
    kfs = the_map.recent_keyframes(2 ** (n - 1) + 1)[:-1]
    return [kfs[-(2**k)] for k in range(n) if 2**k <= len(kfs)]


def cull_redundant_keyframes(the_map: Map, config: MappingConfig) -> list[Keyframe]:
    """ORB-SLAM's keyframe culling: release the keyframes whose points other keyframes see well
    enough; returns them, oldest first.

    A keyframe is redundant when at least ``cull_keyframe_share`` of its living points are seen
    by ``cull_keyframe_observers`` other keyframes as well, each at the same pyramid level as
    it or finer, or one level coarser (a point seen that well elsewhere is not needed from it).
    The map's first keyframe and its newest are kept. Keyframes are judged oldest first, and a
    culled one no longer counts as an observer, so two keyframes that see the same points are
    not both culled for each other.
    """
    if config.cull_keyframe_share <= 0 or len(the_map.keyframes) < 3:
        return []
    kfs = [kf for kf in the_map.keyframes if kf.has_data]
    seen = [kf.point_ids >= 0 for kf in kfs]
    ids = np.unique(np.concatenate([kf.point_ids[s] for kf, s in zip(kfs, seen)]))
    # level[r, c]: the pyramid level at which keyframe r sees point ids[c] (a large value: not)
    level = np.full((len(kfs), len(ids)), np.iinfo(np.int32).max, np.int64)
    for r, (kf, s) in enumerate(zip(kfs, seen)):
        level[r, np.searchsorted(ids, kf.point_ids[s])] = kf.keypoints.octaves[s]
    keep = {the_map.keyframes[0].id, the_map.keyframes[-1].id}
    culled = []
    for r, kf in enumerate(kfs):
        if kf.id in keep:
            continue
        cols = np.searchsorted(ids, kf.point_ids[seen[r]])
        cols = cols[the_map.alive[ids[cols]]]
        if len(cols) == 0:
            continue
        others = level[:, cols] <= level[r, cols] + 1
        others[r] = False
        share = float((others.sum(axis=0) >= config.cull_keyframe_observers).mean())
        if share >= config.cull_keyframe_share:
            the_map.covisibility()
            the_map.release(kf, culled=True)
            level[r] = np.iinfo(np.int32).max
            culled.append(kf)
    return culled
