"""ATE of a run made of several maps: each map segment aligned on its own, errors pooled.

A monocular odometry that loses tracking and starts a new map (a reinitialization) gives each
map its own origin and its own scale: one Sim(3) over the whole run would have to bend one
map's scale to fit the other's, and its error would say more about that misfit than about
either map. So the estimate is cut where each new map begins, each piece (a *segment*) is
associated and aligned with its own Sim(3) (:func:`~pyvslam.evaluation.ate.evaluate`), and the
run's figures are computed over all segments' aligned errors pooled: the RMSE is
``sqrt(mean(e_i^2))`` over every matched pose of every segment, not a mean of segment RMSEs.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import EvaluationError
from ..types import Trajectory
from .ate import AteResult, evaluate

logger = logging.getLogger(__name__)

POOLING = (
    "each segment (one map) aligned with its own transform; rmse, mean, median, std, max, "
    "min over all segments' aligned errors pooled; rpe over consecutive poses within a segment"
)


@dataclass(frozen=True)
class SegmentAte:
    """The ATE of one map segment.

    Attributes:
        first_time, last_time: timestamps (s) of the segment's first and last estimated pose.
        first_frame, last_frame: their frame indices (-1 when not known).
        n_poses: estimated poses in the segment.
        n_matched: of those, associated with ground truth (0 when not evaluated).
        rmse: ATE RMSE (m) after the segment's own alignment; None when not evaluated.
        scale: the segment's own Sim(3) scale; None when not evaluated.
        skipped: why the segment could not be evaluated ("" when it was).
    """

    first_time: float
    last_time: float
    first_frame: int
    last_frame: int
    n_poses: int
    n_matched: int = 0
    rmse: float | None = None
    scale: float | None = None
    skipped: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "first_frame": self.first_frame,
            "last_frame": self.last_frame,
            "first_time": self.first_time,
            "last_time": self.last_time,
            "n_poses": self.n_poses,
            "n_matched": self.n_matched,
            "rmse": self.rmse,
            "scale": self.scale,
            "skipped": self.skipped,
        }


def split_at_times(traj: Trajectory, starts: Sequence[float]) -> list[Trajectory]:
    """``traj`` cut before each time in ``starts`` (s); empty pieces are left out.

    A pose at exactly a start time belongs to the segment that starts there.
    """
    cuts = np.searchsorted(traj.timestamps, np.sort(np.asarray(starts, np.float64)), "left")
    bounds = [0, *cuts.tolist(), len(traj)]
    pieces = []
    for lo, hi in itertools.pairwise(bounds):
        if hi > lo:
            pieces.append(Trajectory(traj.timestamps[lo:hi], traj.T_world_cam[lo:hi]))
    return pieces


def evaluate_segments(
    segments: Sequence[Trajectory],
    gt: Trajectory,
    align: str = "sim3",
    max_diff: float = 0.01,
    frames: Sequence[tuple[int, int]] | None = None,
) -> AteResult:
    """ATE of a run of several maps: one alignment per segment, statistics pooled.

    Args:
        segments: the estimate of each map, in time order (:func:`split_at_times`).
        gt: the ground truth.
        align: as :func:`~pyvslam.evaluation.ate.evaluate`, applied per segment.
        max_diff: association tolerance (s).
        frames: (first, last) frame index of each segment, for the report; None: unknown.
    Returns:
        An AteResult over the pooled errors; its ``segments`` lists each segment, and its
        ``scale`` is that of the segment with the most matched poses.
    Raises:
        EvaluationError: no segment could be evaluated (each too short or degenerate).
    """
    if frames is not None and len(frames) != len(segments):
        raise ValueError(f"{len(frames)} frame ranges for {len(segments)} segments")
    parts: list[AteResult] = []
    infos: list[SegmentAte] = []
    for k, seg in enumerate(segments):
        first, last = frames[k] if frames is not None else (-1, -1)
        base = {
            "first_time": float(seg.timestamps[0]),
            "last_time": float(seg.timestamps[-1]),
            "first_frame": int(first),
            "last_frame": int(last),
            "n_poses": len(seg),
        }
        try:
            res = evaluate(seg, gt, align=align, max_diff=max_diff, est_name=f"segment {k}")
        except EvaluationError as exc:
            logger.warning("segment %d (%d poses) not evaluated: %s", k, len(seg), exc)
            infos.append(SegmentAte(**base, skipped=str(exc)))
            continue
        parts.append(res)
        infos.append(SegmentAte(**base, n_matched=res.n_matched, rmse=res.rmse, scale=res.scale))
    if not parts:
        raise EvaluationError(f"none of the {len(segments)} segments could be evaluated")
    return _pooled(parts, tuple(infos), align, max_diff)


def _pooled(
    parts: list[AteResult], infos: tuple[SegmentAte, ...], align: str, max_diff: float
) -> AteResult:
    """One AteResult over the errors of all evaluated segments."""
    errors = np.concatenate([p.errors for p in parts])
    # RPE pairs live within a segment: each segment contributes n_matched - 1 of them.
    n_rpe = np.array([p.n_matched - 1 for p in parts], np.float64)
    rpe_sq = np.array([p.rpe_rmse**2 for p in parts])
    rpe_mean = np.array([p.rpe_mean for p in parts])
    longest = max(parts, key=lambda p: p.n_matched)
    return AteResult(
        rmse=float(np.sqrt(np.mean(errors**2))),
        mean=float(np.mean(errors)),
        median=float(np.median(errors)),
        std=float(np.std(errors)),
        max=float(np.max(errors)),
        min=float(np.min(errors)),
        n_matched=len(errors),
        scale=longest.scale,
        rpe_rmse=float(np.sqrt(np.sum(n_rpe * rpe_sq) / n_rpe.sum())),
        rpe_mean=float(np.sum(n_rpe * rpe_mean) / n_rpe.sum()),
        errors=errors,
        timestamps=np.concatenate([p.timestamps for p in parts]),
        est_aligned=np.concatenate([p.est_aligned for p in parts]),
        gt_positions=np.concatenate([p.gt_positions for p in parts]),
        align=align,
        max_diff=float(max_diff),
        segments=infos,
    )
