"""The global bundle adjustment after a loop: every keyframe of the map and every point seen.

The pose graph (:mod:`pyvslam.backend.pose_graph`) bends the keyframes by relative
similarities alone; the global bundle adjustment then refines all of them, and the points,
against the pixels, as ORB-SLAM does after a loop. Keyframes that still hold observations give
them; keyframes released from the local map give their landmarks (the pixels at which they saw
their points, :class:`~pyvslam.mapping.map.Landmarks`). One keyframe is held fixed, the
recognized one (ORB-SLAM holds one too, its first). The monocular scale is then free, a
direction along which the error does not change, and the optimization may drift along it (it
made the sweep preset's map 2.2 times as large after a blackout): the adjustment reports that
drift (``scale``, the keyframes' distances from the held one, after to before), and the frames
tracked from each keyframe are scaled with it (:meth:`~pyvslam.atlas.PoseRecord.rescale`). A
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
    after = {
        k: orthonormalize(res.T_world_cam[i])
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
        res.points_xyz[valid],
        outliers,
    )
    stats = {
        "keyframes": len(ids),
        "points": int(valid.sum()),
        "observations": len(window.obs_kf),
        "error_before": float(res.initial_error),
        "error_after": float(res.final_error),
        "scale": _scale_drift(window, res.T_world_cam),
    }
    log.debug("global BA: %s", stats)
    return stats, {k: after[k] @ invert(before[k]) for k in before}


def _scale_drift(window: Window, T_world_cam: np.ndarray) -> float:
    """How many times larger the optimization made the map: the least-squares ratio of the
    keyframes' distances from the held keyframe, after to before (1 with more than one held,
    which holds the scale)."""
    fixed = np.flatnonzero(window.problem.fixed)
    if len(fixed) != 1:
        return 1.0
    centre = T_world_cam[fixed[0], :3, 3]
    was = window.problem.T_world_cam[:, :3, 3] - centre
    now = T_world_cam[:, :3, 3] - centre
    norm = float((was * was).sum())
    s = float((now * was).sum()) / norm if norm > 0 else 1.0
    return s if s > 0 else 1.0
