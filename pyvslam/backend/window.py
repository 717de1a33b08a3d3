"""Which keyframes and points go into local bundle adjustment, and writing the result back.

The window is the last ``window_size`` keyframes that still hold observations; its oldest
``fixed_keyframes`` are held fixed (the gauge, and for monocular the scale). Every living point
those keyframes observe enters, with all their observations of it. The optimizer itself lives
in :mod:`pyvslam.backend.bundle_adjustment` (the only gtsam import).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config import BackendConfig
from ..frontend.features import level_sigma
from ..frontend.pose import orthonormalize
from ..mapping.map import Map

if TYPE_CHECKING:  # gtsam loads only when a window is optimized
    from .bundle_adjustment import BAProblem, BAResult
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


@dataclass(frozen=True)
class Window:
    """One local BA, built from the map (:func:`build_window`), applied by :func:`apply_window`.

    Attributes:
        keyframes: the window's keyframes, oldest first.
        point_ids: (P,) map ids of its points; obs_kf, obs_kp: (O,) each observation's
            keyframe (index into ``keyframes``) and keypoint.
        problem: what the optimizer gets; options: its keyword arguments.
    """

    keyframes: list
    point_ids: np.ndarray
    obs_kf: np.ndarray
    obs_kp: np.ndarray
    problem: BAProblem
    options: dict


def build_window(
    the_map: Map,
    K: np.ndarray,
    config: BackendConfig,
    scale_factor: float,
    n_fixed: int | None = None,
) -> Window | None:
    """The local BA of the map as it stands: the last ``window_size`` keyframes, the oldest
    ``n_fixed`` of them fixed (default: the config's; the two-view initialization fixes one).

    None when the window is too small to optimize.
    """
    from .bundle_adjustment import BAProblem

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
        "huber_px": config.huber_px,
        "max_iterations": config.iterations,
        "gate_px": config.gate_px,
    }
    return Window(kfs, pids, obs_kf, obs_kp, problem, options)


def solve_window(window: Window, helper: BundleAdjustHelper | None = None) -> BAResult:
    """Optimize a window: in the helper process when there is one that can, else here."""
    from .bundle_adjustment import bundle_adjust

    res = helper.solve(window.problem, **window.options) if helper is not None else None
    return res if res is not None else bundle_adjust(window.problem, **window.options)


def apply_window(the_map: Map, window: Window, res: BAResult) -> WindowStats:
    """Write an optimized window into the map; its outlier observations are removed.

    The map must not have changed since :func:`build_window` (keyframes, points and
    observations; tracking's visible/found counters may have).
    """
    fixed = window.problem.fixed
    for i, kf in enumerate(window.keyframes):
        if not fixed[i]:
            kf.T_world_cam = orthonormalize(res.T_world_cam[i])
    pids = window.point_ids
    the_map.xyz[pids[res.point_valid]] = res.points_xyz[res.point_valid]
    _remove_outliers(the_map, window.keyframes, window.obs_kf, window.obs_kp, ~res.obs_inlier)
    return WindowStats(
        len(window.keyframes),
        len(pids),
        len(window.obs_kf),
        int((~res.obs_inlier).sum()),
        res.initial_error,
        res.final_error,
    )


def local_bundle_adjustment(
    the_map: Map,
    K: np.ndarray,
    config: BackendConfig,
    scale_factor: float,
    n_fixed: int | None = None,
    helper: BundleAdjustHelper | None = None,
) -> WindowStats | None:
    """Optimize the window in place: :func:`build_window`, solve, :func:`apply_window`.

    Args:
        n_fixed: how many of the oldest window keyframes to hold fixed (default: the config's;
            the two-view initialization fixes one, since its second view is what is optimized).
        helper: a helper process to optimize in (:mod:`.helper`; same result, but the GIL
            stays free meanwhile); in this process when None or when it cannot.

    Returns:
        Statistics, or None when the window is too small to optimize.
    """
    window = build_window(the_map, K, config, scale_factor, n_fixed)
    if window is None:
        return None
    return apply_window(the_map, window, solve_window(window, helper))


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
