"""Absolute and relative trajectory error, computed by evo exactly as ``evo_ape``/``evo_rpe`` do.

The steps follow ``evo_ape tum GT EST -as``:

1. associate poses by timestamp (nearest time within ``max_diff`` seconds; evo's default 0.01);
2. align the estimate onto the ground truth with Umeyama's method, with scale (Sim(3), the only
   meaningful choice for monocular odometry), without (SE(3)), or not at all;
3. the translation error of each matched pose: ``|p_gt - (s R p_est + t)|`` in ground-truth
   units (metres), summarised as RMSE, mean, median, std, max, min (the paper's table columns);
4. RPE: translation part of the relative motion over 1 frame, on the aligned estimate.

evo is imported inside the functions: it is slow to import and only this package needs it.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, EvaluationError
from ..io import count_columns, read_trajectory, tq_from_poses
from ..types import Trajectory

logger = logging.getLogger(__name__)

ALIGNMENTS = ("sim3", "se3", "none")
MIN_MATCHES = 3  # Umeyama needs 3 non-collinear points for a unique rotation
DEGENERATE_EXTENT = 1e-9  # positions spread less than this (units) carry no shape to align


@dataclass(frozen=True)
class AteResult:
    """Errors of one estimate against ground truth, after association and alignment.

    Attributes:
        rmse, mean, median, std, max, min: statistics of ``errors`` (ground-truth units, m).
        n_matched: number of associated poses M.
        scale: the Sim(3) scale applied to the estimate (1.0 for se3/none).
        rpe_rmse, rpe_mean: relative translation error over 1 frame (m), aligned estimate.
        errors: (M,) translation error of each matched pose.
        timestamps: (M,) seconds of the matched poses (the ground truth's clock).
        est_aligned: (M, 3) positions of the aligned estimate.
        gt_positions: (M, 3) matched ground-truth positions.
        align: "sim3", "se3" or "none".
        max_diff: association tolerance used (s).
        segments: per map segment figures (:class:`~pyvslam.evaluation.segments.SegmentAte`)
            when the estimate was evaluated in segments (``evaluate_segments``), each aligned
            on its own and the statistics above pooled over all of them; () otherwise.
    """

    rmse: float
    mean: float
    median: float
    std: float
    max: float
    min: float
    n_matched: int
    scale: float
    rpe_rmse: float
    rpe_mean: float
    errors: np.ndarray
    timestamps: np.ndarray
    est_aligned: np.ndarray
    gt_positions: np.ndarray
    align: str = "sim3"
    max_diff: float = 0.01
    segments: tuple = ()

    def __post_init__(self) -> None:
        m = self.n_matched
        for name, shape in (
            ("errors", (m,)),
            ("timestamps", (m,)),
            ("est_aligned", (m, 3)),
            ("gt_positions", (m, 3)),
        ):
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"AteResult.{name} has shape {getattr(self, name).shape}, expected {shape}"
                )

    def as_dict(self) -> dict[str, Any]:
        """The scalar figures, for ``run.json`` (arrays left out: they belong in the TUM file)."""
        keys = (
            "rmse",
            "mean",
            "median",
            "std",
            "max",
            "min",
            "scale",
            "rpe_rmse",
            "rpe_mean",
            "max_diff",
        )
        out: dict[str, Any] = {k: float(getattr(self, k)) for k in keys}
        out["n_matched"] = int(self.n_matched)
        out["align"] = self.align
        if self.segments:
            from .segments import POOLING

            out["n_segments"] = len(self.segments)
            out["pooling"] = POOLING
            out["segments"] = [seg.as_dict() for seg in self.segments]
        return out

    def summary(self) -> str:
        """One line: ``ATE (sim3-aligned, 96 poses): rmse 0.2477 m, mean ..; scale ..; RPE ..``.

        Lengths are in the ground truth's unit (metres for TUM and KITTI).
        """
        return (
            f"ATE ({self.align}-aligned, {self.n_matched} poses{self._segments_text()}): "
            f"rmse {self.rmse:.4f} m, "
            f"mean {self.mean:.4f}, median {self.median:.4f}, std {self.std:.4f}, "
            f"max {self.max:.4f}, min {self.min:.4f}; scale {self.scale:.4f}; "
            f"RPE over 1 frame: rmse {self.rpe_rmse:.4f} m, mean {self.rpe_mean:.4f}"
        )

    def _segments_text(self) -> str:
        n = len(self.segments)
        return "" if n == 0 else f" in {n} segment{'s' if n > 1 else ''} (each aligned, pooled)"


def evaluate(
    est: Trajectory | str | os.PathLike,
    gt: Trajectory | str | os.PathLike,
    align: str = "sim3",
    max_diff: float = 0.01,
    est_name: str = "estimate",
    gt_name: str = "ground truth",
) -> AteResult:
    """ATE and RPE of ``est`` against ``gt``, as ``evo_ape``/``evo_rpe`` compute them.

    Args:
        est: the estimated trajectory (any scale for sim3): a :class:`~pyvslam.types.Trajectory`
            or a TUM trajectory file (KITTI files need their times: :func:`evaluate_files`).
        gt: the ground truth, likewise.
        align: "sim3" (Umeyama with scale), "se3" (without) or "none".
        max_diff: largest timestamp difference (s) for two poses to be associated.
        est_name, gt_name: how error messages name the two trajectories (file paths).

    Raises:
        ConfigError: an unknown ``align`` or a negative ``max_diff``.
        EvaluationError: fewer than 3 associated poses, or a degenerate trajectory.
    """
    from evo.core import geometry, sync

    if align not in ALIGNMENTS:
        raise ConfigError(f"align must be one of {', '.join(ALIGNMENTS)}; got {align!r}")
    est, est_name = _as_trajectory(est, est_name, "est")
    gt, gt_name = _as_trajectory(gt, gt_name, "gt")
    if not max_diff >= 0.0:
        raise ConfigError(f"max diff must be a time in seconds >= 0; got {max_diff}")
    evo_gt, evo_est = _associate(est, gt, max_diff, est_name, gt_name, sync)
    scale = 1.0
    if align != "none":
        _check_not_degenerate(evo_est, est_name)
        _check_not_degenerate(evo_gt, gt_name)
        try:
            _, _, scale = evo_est.align(evo_gt, correct_scale=align == "sim3")
        except geometry.GeometryException as exc:
            raise EvaluationError(
                f"cannot align {est_name} to {gt_name} ({align}): {exc}; "
                "the associated positions are probably collinear"
            ) from exc
    return _metrics(evo_est, evo_gt, align, max_diff, float(scale))


def _check_not_degenerate(traj: Any, name: str) -> None:
    """EvaluationError if all positions of an evo trajectory coincide (nothing to align)."""
    extent = float(np.ptp(traj.positions_xyz, axis=0).max())
    if extent < DEGENERATE_EXTENT:
        raise EvaluationError(
            f"{name}: the {traj.num_poses} associated positions are all equal "
            f"(spread {extent:.3g}); a trajectory that does not move cannot be aligned"
        )


def _to_evo(traj: Trajectory, name: str) -> Any:
    """A :class:`Trajectory` as evo's ``PoseTrajectory3D`` (quaternions w, x, y, z)."""
    from evo.core.trajectory import PoseTrajectory3D

    positions, quats_xyzw = tq_from_poses(traj.T_world_cam)
    return PoseTrajectory3D(
        positions_xyz=positions,
        orientations_quat_wxyz=np.roll(quats_xyzw, 1, axis=1),
        timestamps=np.asarray(traj.timestamps, dtype=np.float64),
        name=name,
    )


def _associate(
    est: Trajectory, gt: Trajectory, max_diff: float, est_name: str, gt_name: str, sync: Any
) -> tuple[Any, Any]:
    """Associated copies (gt, est) with equal pose counts, or EvaluationError."""
    if len(est) == 0 or len(gt) == 0:
        empty = est_name if len(est) == 0 else gt_name
        raise EvaluationError(f"{empty} holds no poses")
    try:
        evo_gt, evo_est = sync.associate_trajectories(
            _to_evo(gt, gt_name), _to_evo(est, est_name), max_diff=max_diff
        )
    except sync.SyncException:
        n = 0
    else:
        n = evo_est.num_poses
    if n < MIN_MATCHES:
        raise EvaluationError(
            f"only {n} poses of {est_name} ({len(est)} poses) match {gt_name} ({len(gt)} poses) "
            f"within max diff {max_diff} s; expected at least {MIN_MATCHES}. Are both in the "
            "same clock (KITTI files need --est-times/--gt-times)?"
        )
    logger.debug("associated %d of %d estimated poses", n, len(est))
    return evo_gt, evo_est


def _metrics(evo_est: Any, evo_gt: Any, align: str, max_diff: float, scale: float) -> AteResult:
    """APE and RPE (translation part) of an associated, aligned pair."""
    from evo.core import metrics
    from evo.core.units import Unit

    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((evo_gt, evo_est))
    stats = ape.get_all_statistics()
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part, delta=1, delta_unit=Unit.frames, all_pairs=False
    )
    rpe.process_data((evo_gt, evo_est))
    rpe_stats = rpe.get_all_statistics()
    return AteResult(
        rmse=float(stats["rmse"]),
        mean=float(stats["mean"]),
        median=float(stats["median"]),
        std=float(stats["std"]),
        max=float(stats["max"]),
        min=float(stats["min"]),
        n_matched=int(evo_est.num_poses),
        scale=scale,
        rpe_rmse=float(rpe_stats["rmse"]),
        rpe_mean=float(rpe_stats["mean"]),
        errors=np.asarray(ape.error, dtype=np.float64),
        timestamps=np.asarray(evo_gt.timestamps, dtype=np.float64).copy(),
        est_aligned=np.asarray(evo_est.positions_xyz, dtype=np.float64).copy(),
        gt_positions=np.asarray(evo_gt.positions_xyz, dtype=np.float64).copy(),
        align=align,
        max_diff=float(max_diff),
    )


def _as_trajectory(value: Any, name: str, what: str) -> tuple[Trajectory, str]:
    """A Trajectory as it is, a path read as a trajectory file (named by its path)."""
    if isinstance(value, Trajectory):
        return value, name
    if isinstance(value, (str, os.PathLike)):
        return read_trajectory(value), str(Path(value))
    raise EvaluationError(
        f"{what} must be a pyvslam.types.Trajectory or a trajectory file path, "
        f"got {type(value).__name__}"
    )


def evaluate_files(
    est_path: str | os.PathLike,
    gt_path: str | os.PathLike,
    align: str = "sim3",
    max_diff: float = 0.01,
    est_times: str | os.PathLike | None = None,
    gt_times: str | os.PathLike | None = None,
) -> AteResult:
    """:func:`evaluate` on two files, each TUM (8 columns) or KITTI (12 columns).

    KITTI files carry no timestamps: give a ``times.txt`` for each, or give neither and the
    poses are matched by row index (then both files must have the same number of rows).

    Raises:
        TrajectoryFileError: a file is missing or malformed (file:line in the message).
        EvaluationError: as :func:`evaluate`, or a KITTI file with no times against a timed one.
    """
    est_indexed = est_times is None and count_columns(est_path) == 12
    gt_indexed = gt_times is None and count_columns(gt_path) == 12
    est = read_trajectory(est_path, est_times)
    gt = read_trajectory(gt_path, gt_times)
    if est_indexed != gt_indexed:
        untimed, flag = (est_path, "--est-times") if est_indexed else (gt_path, "--gt-times")
        raise EvaluationError(
            f"{untimed} is a KITTI file without timestamps but the other file is timed; "
            f"pass its times.txt ({flag}) so the poses can be associated"
        )
    if est_indexed and len(est) != len(gt):
        raise EvaluationError(
            f"{est_path} has {len(est)} poses and {gt_path} has {len(gt)}: KITTI files without "
            "times are matched by row, so they must have equal length (or pass "
            "--est-times/--gt-times)"
        )
    return evaluate(
        est,
        gt,
        align=align,
        max_diff=max_diff,
        est_name=str(Path(est_path)),
        gt_name=str(Path(gt_path)),
    )
