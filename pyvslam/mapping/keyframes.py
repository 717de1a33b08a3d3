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
