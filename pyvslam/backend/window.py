"""Which keyframes and points go into local bundle adjustment, and writing the result back.

The window is the last ``window_size`` keyframes that still hold observations; its oldest
``fixed_keyframes`` are held fixed (the gauge, and for monocular the scale). Every living point
those keyframes observe enters, with all their observations of it. The optimizer itself lives
in :mod:`pyvslam.backend.bundle_adjustment` (the only gtsam import).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..config import BackendConfig
from ..frontend.features import level_sigma
from ..frontend.pose import orthonormalize
from ..mapping.map import Map
from .helper import BundleAdjustHelper

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WindowStats:
    """What one local BA did: keyframes, points, observations and outliers removed."""

    n_keyframes: int
    n_points: int
    n_observations: int
    n_outliers: int
    initial_error: float
    final_error: float


def local_bundle_adjustment(
    the_map: Map,
    K: np.ndarray,
    config: BackendConfig,
    scale_factor: float,
    n_fixed: int | None = None,
    helper: BundleAdjustHelper | None = None,
) -> WindowStats | None:
    """Optimize the window in place; outlier observations are removed from the map.

    Args:
        n_fixed: how many of the oldest window keyframes to hold fixed (default: the config's;
            the two-view initialization fixes one, since its second view is what is optimized).
        helper: a helper process to optimize in (:mod:`.helper`; same result, but the GIL
            stays free meanwhile); in this process when None or when it cannot.

    Returns:
        Statistics, or None when the window is too small to optimize.
    """
    from .bundle_adjustment import BAProblem, bundle_adjust

    kfs = the_map.recent_keyframes(config.window_size)
    if len(kfs) <= config.fixed_keyframes and len(kfs) < 2:
        return None
    n_fixed = min(config.fixed_keyframes if n_fixed is None else n_fixed, len(kfs) - 1)
    built = _observations(the_map, kfs)
    if built is None:
        return None
    pids, obs_kf, obs_kp, obs_point, uv, octs = built
    fixed = np.zeros(len(kfs), bool)
    fixed[:n_fixed] = True
    problem = BAProblem(
        K=np.asarray(K, np.float64),
        T_world_cam=np.stack([kf.T_world_cam for kf in kfs]),
        fixed=fixed,
        points_xyz=the_map.xyz[pids].astype(np.float64),
        obs_kf=obs_kf,
        obs_point=obs_point,
        obs_uv=uv,
        obs_sigma=config.pixel_sigma * level_sigma(octs, scale_factor),
    )
    options = {
        "huber_px": config.huber_px, "max_iterations": config.iterations, "gate_px": config.gate_px
    }
    res = helper.solve(problem, **options) if helper is not None else None
    if res is None:
        res = bundle_adjust(problem, **options)
    for i, kf in enumerate(kfs):
        if not fixed[i]:
            kf.T_world_cam = orthonormalize(res.T_world_cam[i])
    the_map.xyz[pids[res.point_valid]] = res.points_xyz[res.point_valid]
    _remove_outliers(the_map, kfs, obs_kf, obs_kp, ~res.obs_inlier)
    n_out = int((~res.obs_inlier).sum())
    return WindowStats(
        len(kfs), len(pids), len(obs_point), n_out, res.initial_error, res.final_error
    )


def _observations(the_map: Map, kfs: list):
    """Every observation of the window: (point ids (P,), obs keyframe (O,), keypoint (O,),
    point index (O,), pixels (O, 2), octaves (O,)), or None when there is none."""
    obs_kp = [np.flatnonzero(kf.point_ids >= 0) for kf in kfs]
    if sum(len(kp) for kp in obs_kp) == 0:
        return None
    obs_kf = np.concatenate([np.full(len(kp), i, np.int64) for i, kp in enumerate(obs_kp)])
    pid_all = np.concatenate([kf.point_ids[kp] for kf, kp in zip(kfs, obs_kp)])
    pids, obs_point = np.unique(pid_all, return_inverse=True)
    uv = np.concatenate([kf.uv[kp] for kf, kp in zip(kfs, obs_kp)]).astype(np.float64)
    octs = np.concatenate([kf.keypoints.octaves[kp] for kf, kp in zip(kfs, obs_kp)])
    return pids, obs_kf, np.concatenate(obs_kp), obs_point.astype(np.int64), uv, octs


def _remove_outliers(
    the_map: Map, kfs, obs_kf: np.ndarray, obs_kp: np.ndarray, outlier: np.ndarray
) -> None:
    for i, kf in enumerate(kfs):
        sel = outlier & (obs_kf == i)
        if sel.any():
            the_map.remove_observations(kf, obs_kp[sel])
