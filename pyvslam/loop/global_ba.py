"""The global bundle adjustment after a loop: every keyframe of the map and every point seen.

The pose graph (:mod:`pyvslam.backend.pose_graph`) bends the keyframes by relative
similarities alone; the global bundle adjustment then refines all of them, and the points,
against the pixels, as ORB-SLAM does after a loop. Keyframes that still hold observations give
them; keyframes released from the local map give their landmarks (the pixels at which they saw
their points, :class:`~pyvslam.mapping.map.Landmarks`). One keyframe is held fixed, the
recognized one (ORB-SLAM holds one too, its first): the monocular scale is left free (a direction
along which the error does not change, which the Levenberg-Marquardt damping holds still). A
second fixed keyframe would impose its baseline to the first on the whole map, and the next
keyframe may be a frame away (measured on the loop and sweep presets: benchmarks/RESULTS.md).

It takes seconds, so it does not stop the tracking (ORB-SLAM runs it in its own thread): the
problem is built at the loop (:func:`start_global_adjustment`), optimized in a helper process
while the next frames are tracked and mapped, and written into the map at a frame fixed by the
sequence (``loop.global_ba_delay_frames`` later, :func:`finish_global_adjustment`), so a run
repeats bit for bit however fast the helper was. The map went on meanwhile; the write is the
one ORB-SLAM makes after its global BA: the optimized keyframes and points take the new
values, a keyframe made since follows its parent in the spanning tree, and a point made since
follows the keyframe that made it.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..backend.window import Window, build_window
from ..config import VOConfig
from ..geometry import invert, orthonormalize
from ..mapping.map import Keyframe, Map

if TYPE_CHECKING:
    from ..backend.helper import BundleAdjustHelper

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


@dataclass
class PendingAdjustment:
    """A global bundle adjustment out in the helper (or to be made here when it lands).

    Attributes:
        the_map: the map it was built from and is written into.
        window: the problem as the map stood at the loop (its keyframes in order).
        ticket: the helper's ticket (None: optimized here when it lands); helper: which one.
        due: the index of the first frame it is written before.
        record: the loop's record in ``run.json``, which gets ``global_ba`` when it lands.
    """

    the_map: Map
    window: Window
    ticket: int | None
    helper: BundleAdjustHelper | None
    due: int
    record: dict


def start_global_adjustment(
    the_map: Map,
    K: np.ndarray,
    config: VOConfig,
    fixed: set[int],
    helper: BundleAdjustHelper | None,
    due: int,
    record: dict,
) -> PendingAdjustment | None:
    """The problem of every keyframe of ``the_map`` (but those in ``fixed``, ids, held) and
    every point they see, sent to ``helper`` when there is one and it takes it; None when
    there is nothing to optimize."""
    kfs = [kf for kf in the_map.keyframes if kf.has_data or kf.archive is not None]
    is_fixed = np.array([kf.id in fixed for kf in kfs])
    backend = dataclasses.replace(config.backend, iterations=config.loop.global_ba_iterations)
    scale = config.features.scale_factor
    views = [_view(kf) for kf in kfs]
    window = build_window(views, is_fixed, the_map.xyz, the_map.generation, K, backend, scale)
    if window is None:
        return None
    ticket = helper.submit(window.problem, **window.options) if helper is not None else None
    return PendingAdjustment(the_map, window, ticket, helper, due, record)


def finish_global_adjustment(
    pending: PendingAdjustment, timeout_s: float | None = None
) -> tuple[dict, dict[int, np.ndarray]]:
    """Write a global bundle adjustment into its map as the map is now (waiting for the helper
    at most ``timeout_s``). Returns what it did and each keyframe's correction (id -> (4, 4)
    new pose times the inverse of the pose before)."""
    from ..backend.bundle_adjustment import bundle_adjust

    the_map, window, helper = pending.the_map, pending.window, pending.helper
    res = (
        helper.collect(pending.ticket, timeout_s) if helper and pending.ticket is not None else None
    )
    if res is None:  # no helper took it, or it failed: the same optimization, here
        res = bundle_adjust(window.problem, **window.options)
    ids = [view.id for view in window.keyframes]
    by_id = {kf.id: kf for kf in the_map.keyframes}
    before = {k: kf.T_world_cam.copy() for k, kf in by_id.items()}
    T_opt, xyz_opt = _held_scale(window, res.T_world_cam, res.points_xyz)
    after = {
        k: orthonormalize(T_opt[i])
        for i, k in enumerate(ids)
        if k in by_id and not window.problem.fixed[i]
    }
    in_window, parent = set(ids), the_map.covisibility().parent
    for k in sorted(by_id):  # parents before children: a parent is an older keyframe
        if k not in after:
            p = parent.get(k) if k not in in_window else None
            move = after[p] @ invert(before[p]) if p in after else np.eye(4)
            after[k] = orthonormalize(move @ before[k])
    the_map.correct(before, after)
    valid = res.point_valid & the_map.alive[window.point_ids]
    # what kept its point since is removed where the optimization found it an outlier
    obs_ids = window.point_ids[window.problem.obs_point]
    outliers = []
    for i, k in enumerate(ids):
        kf = by_id.get(k)
        if kf is not None and kf.has_data:
            mine = res.obs_outlier & (window.obs_kf == i)
            kp = window.obs_kp[mine]
            outliers.append((kf, kp[kf.point_ids[kp] == obs_ids[mine]]))
    archived = {k: after[k] for k in in_window if k in by_id and by_id[k].archive is not None}
    the_map.apply_adjustment(
        the_map.generation,
        archived,
        window.point_ids[valid],
        xyz_opt[valid],
        outliers,
    )
    stats = {
        "keyframes": len(ids),
        "points": int(valid.sum()),
        "observations": len(window.obs_kf),
        "error_before": float(res.initial_error),
        "error_after": float(res.final_error),
    }
    log.debug("global BA: %s", stats)
    return stats, {k: after[k] @ invert(before[k]) for k in before}


def _held_scale(
    window: Window, T_world_cam: np.ndarray, points_xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The optimized keyframes and points at the map's scale before the adjustment.

    With one keyframe held the error does not change when everything is scaled about that
    keyframe's centre, and the optimization does drift along that direction (it scaled the
    sweep preset's map by 2.2 after a blackout). The frames tracked from a keyframe, the motion
    model and the points made while the adjustment ran are all at the scale before, so the
    result is scaled back: by the least-squares ratio of the keyframes' distances from the
    held one, after to before. With more keyframes held the scale is held already.
    """
    fixed = np.flatnonzero(window.problem.fixed)
    if len(fixed) != 1:
        return T_world_cam, points_xyz
    centre = T_world_cam[fixed[0], :3, 3]
    was = window.problem.T_world_cam[:, :3, 3] - centre
    now = T_world_cam[:, :3, 3] - centre
    norm = float((was * was).sum())
    if not norm > 0:
        return T_world_cam, points_xyz
    s = float((now * was).sum()) / norm
    if not s > 0:
        return T_world_cam, points_xyz
    T = T_world_cam.copy()
    T[:, :3, 3] = centre + now / s
    return T, centre + (points_xyz - centre) / s
