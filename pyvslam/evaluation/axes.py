"""How much of the camera's translation a run recovers along each of the camera's own axes.

For every posed frame and the one ``frames`` posed frames later, the translation between them
is taken in the first one's camera (x right, y down, z forward), for the run and for the ground
truth. One factor scales the run's steps to metres (least squares over all of them); then, per
axis, the slope of the run's component on the true one (1: recovered, 0: not seen at all).

A monocular camera cannot tell a small step sideways from a small turn unless its map knows
which points are near and which far. When the map's depths are noisy, the tracking reads part
of every sideways step as a turn: the x and y slopes fall below 1 while z (a step forward, which
no turn imitates) stays near 1. Where the true motion is mostly turning, such a run can score a
low ATE while it hardly moves sideways at all. One map's trajectory at a time: a run with new
maps has one scale per map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..datasets.tum import associate
from ..errors import DatasetError, EvaluationError
from ..geometry import invert
from ..types import Trajectory

MAX_TIME_DIFF_S = 0.02  # a run's pose and a true pose this close in time are one instant


@dataclass(frozen=True)
class AxisRecovery:
    """Per camera axis (x, y, z): true rms step (m), the run's rms step (m, scaled), the slope
    of the run's component on the true one, their correlation; and the scale and step count."""

    true_rms: np.ndarray
    run_rms: np.ndarray
    slope: np.ndarray
    correlation: np.ndarray
    metres_per_unit: float
    steps: int


def relative_steps(T_world_cam: np.ndarray, frames: int) -> np.ndarray:
    """(N - frames, 3) translation from pose i to pose i + frames, in camera i."""
    n = len(T_world_cam) - frames
    return np.stack([(invert(T_world_cam[i]) @ T_world_cam[i + frames])[:3, 3] for i in range(n)])


def translation_axes(est: Trajectory, gt: Trajectory, frames: int = 10) -> AxisRecovery:
    """The run ``est`` against the ground truth ``gt`` (same clock), steps ``frames`` apart."""
    try:  # the true pose nearest in time to each of the run's, as a sequence's images get theirs
        truth = associate(gt, est.timestamps, MAX_TIME_DIFF_S)
    except DatasetError:  # none within the bound
        truth = Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
    if len(truth) < frames + 3:
        raise EvaluationError(
            f"{len(truth)} of {len(est)} poses have a true pose within "
            f"{MAX_TIME_DIFF_S} s; expected at least {frames + 3} for steps of {frames} frames"
        )
    run = relative_steps(est.T_world_cam[np.isin(est.timestamps, truth.timestamps)], frames)
    true = relative_steps(truth.T_world_cam, frames)
    scale = float(np.sum(run * true) / np.sum(run * run))
    run = scale * run
    return AxisRecovery(
        true_rms=np.sqrt(np.mean(true**2, axis=0)),
        run_rms=np.sqrt(np.mean(run**2, axis=0)),
        slope=np.sum(run * true, axis=0) / np.sum(true * true, axis=0),
        correlation=np.array([np.corrcoef(run[:, a], true[:, a])[0, 1] for a in range(3)]),
        metres_per_unit=scale,
        steps=len(run),
    )
