"""The global bundle adjustment after a loop: every keyframe of the map and every point seen.

The pose graph (:mod:`pyvslam.backend.pose_graph`) bends the keyframes by relative
similarities alone; the global bundle adjustment then refines all of them, and the points,
against the pixels, as ORB-SLAM does after a loop. Keyframes that still hold observations give
them; keyframes released from the local map give their landmarks (the pixels at which they saw
their points, :class:`~pyvslam.mapping.map.Landmarks`). Two keyframes are held fixed, the
recognized one and the one after it: the gauge and the monocular scale.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from ..backend.window import build_window, solve_window
from ..config import VOConfig
from ..geometry import orthonormalize
from ..mapping.map import Keyframe, Map

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Octaves:
    octaves: np.ndarray


@dataclass(frozen=True)
class _View:
    """A released keyframe as the window builder reads one: its id, pose and landmarks."""

    id: int
    T_world_cam: np.ndarray
    point_ids: np.ndarray
    uv: np.ndarray
    keypoints: _Octaves


def _view(kf: Keyframe):
    if kf.has_data:
        return kf
    a = kf.archive
    return _View(kf.id, kf.T_world_cam, a.point_ids, a.uv, _Octaves(a.octaves))


def global_adjustment(the_map: Map, K: np.ndarray, config: VOConfig, fixed: set[int]) -> dict:
    """Optimize every keyframe of ``the_map`` (but those in ``fixed``, ids) and every point they
    see; outlier observations of keyframes holding data are removed. Returns what it did."""
    kfs = [kf for kf in the_map.keyframes if kf.has_data or kf.archive is not None]
    views = [_view(kf) for kf in kfs]
    is_fixed = np.array([kf.id in fixed for kf in kfs])
    backend = dataclasses.replace(config.backend, iterations=config.loop.global_ba_iterations)
    scale = config.features.scale_factor
    window = build_window(views, is_fixed, the_map.xyz, the_map.generation, K, backend, scale)
    if window is None:
        return {}
    res = solve_window(window)
    poses = {
        kf.id: orthonormalize(res.T_world_cam[i]) for i, kf in enumerate(kfs) if not is_fixed[i]
    }
    outlier = res.obs_outlier
    outliers = [
        (kf, window.obs_kp[outlier & (window.obs_kf == i)])
        for i, kf in enumerate(kfs)
        if kf.has_data
    ]
    valid = res.point_valid
    the_map.apply_adjustment(
        window.generation, poses, window.point_ids[valid], res.points_xyz[valid], outliers
    )
    stats = {
        "keyframes": len(kfs),
        "points": int(valid.sum()),
        "observations": len(window.obs_kf),
        "error_before": float(res.initial_error),
        "error_after": float(res.final_error),
    }
    log.debug("global BA: %s", stats)
    return stats
