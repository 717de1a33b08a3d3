"""A local bundle-adjustment window: built from keyframes of the map, written back into it.

The keyframes come chosen (the map's local mapper picks them, the ORB-SLAM way: those covisible
with the newest keyframe are optimized, every other keyframe that observes their points is held
fixed). Every living point the optimized keyframes observe enters, with all the observations of
it by the window's keyframes, fixed ones included. The optimizer itself lives in
:mod:`pyvslam.backend.bundle_adjustment` (the only gtsam import).

A window is a snapshot: it records the map's ``generation`` when it was built, and
:func:`apply_window` writes it only into the same generation, so a map that changed while its
window was optimized is an error, not a silent corruption.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config import BackendConfig
from ..geometry import level_sigma, orthonormalize

if TYPE_CHECKING:  # gtsam loads only when a window is optimized
    from .bundle_adjustment import BAProblem, BAResult
    from .helper import BundleAdjustHelper

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WindowStats:
    """What one local BA did: keyframes, points, observations, outliers removed, and the
    observations left out of the graph (their point had one view in the window)."""

    n_keyframes: int
    n_points: int
    n_observations: int
    n_outliers: int
    n_not_in_graph: int
    initial_error: float
    final_error: float


@dataclass(frozen=True)
class Window:
    """One local BA, built by :func:`build_window`, written by :func:`apply_window`.

    Attributes:
        keyframes: the window's keyframes (optimized and fixed), in the order given.
        generation: the map's ``generation`` the window was built from.
        point_ids: (P,) map ids of its points; obs_kf, obs_kp: (O,) each observation's
            keyframe (index into ``keyframes``) and keypoint.
        problem: what the optimizer gets; options: its keyword arguments.
    """

    keyframes: list
    generation: int
    point_ids: np.ndarray
    obs_kf: np.ndarray
    obs_kp: np.ndarray
    problem: BAProblem
    options: dict


def build_window(
    keyframes: list,
    fixed: np.ndarray,
    xyz: np.ndarray,
    generation: int,
    K: np.ndarray,
    config: BackendConfig,
    scale_factor: float,
) -> Window | None:
    """The BA problem of ``keyframes`` as they stand.

    Args:
        keyframes: keyframes holding observations (:class:`~pyvslam.mapping.map.Keyframe`).
        fixed: (M,) bool, the keyframes held fixed (at least one).
        xyz: the map's (N, 3) point positions, indexed by point id.
        generation: the map's generation now.
        K: (3, 3) intrinsics; config: the backend's settings; scale_factor: the pyramid's.

    Returns:
        The window, or None when it holds no observation or nothing to optimize.
    """
    from .bundle_adjustment import BAProblem

    fixed = np.asarray(fixed, bool)
    if len(keyframes) < 2 or fixed.all() or not fixed.any():
        return None
    built = _observations(keyframes)
    if built is None:
        return None
    pids, obs_kf, obs_kp, obs_point, uv, octs = built
    problem = BAProblem(
        K=np.asarray(K, np.float64),
        T_world_cam=np.stack([kf.T_world_cam for kf in keyframes]),
        fixed=fixed,
        points_xyz=xyz[pids].astype(np.float64),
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
    return Window(list(keyframes), generation, pids, obs_kf, obs_kp, problem, options)


def solve_window(window: Window, helper: BundleAdjustHelper | None = None) -> BAResult:
    """Optimize a window: in the helper process when there is one that can, else here."""
    from .bundle_adjustment import bundle_adjust

    res = helper.solve(window.problem, **window.options) if helper is not None else None
    return res if res is not None else bundle_adjust(window.problem, **window.options)


def apply_window(the_map, window: Window, res: BAResult) -> WindowStats:
    """Write an optimized window into ``the_map`` (:class:`~pyvslam.mapping.map.Map`).

    Optimized poses and points are written; outlier observations are removed; observations
    that never entered the graph (their point had a single view in the window) stay as they
    are. Raises :class:`~pyvslam.errors.MapError` when the map changed since the window was
    built.
    """
    fixed = window.problem.fixed
    poses = {
        kf.id: orthonormalize(res.T_world_cam[i])
        for i, kf in enumerate(window.keyframes)
        if not fixed[i]
    }
    valid = res.point_valid
    outlier = res.obs_outlier
    outliers = [
        (kf, window.obs_kp[outlier & (window.obs_kf == i)]) for i, kf in enumerate(window.keyframes)
    ]
    the_map.apply_adjustment(
        window.generation, poses, window.point_ids[valid], res.points_xyz[valid], outliers
    )
    return WindowStats(
        len(window.keyframes),
        len(window.point_ids),
        len(window.obs_kf),
        int(outlier.sum()),
        int((~res.obs_in_graph & ~outlier).sum()),
        res.initial_error,
        res.final_error,
    )


def _observations(kfs: list):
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
