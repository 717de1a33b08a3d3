"""Translation recovered per camera axis (pyvslam.evaluation.axes)."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.errors import EvaluationError
from pyvslam.evaluation.axes import translation_axes
from pyvslam.types import Trajectory


def _walk(n: int = 200, seed: int = 0) -> Trajectory:
    """A camera turning about y while it wanders, 30 Hz."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.cumsum(rng.normal(0, 0.02, n))
    T[:, 0, 0], T[:, 0, 2], T[:, 2, 0], T[:, 2, 2] = (
        np.cos(yaw),
        np.sin(yaw),
        -np.sin(yaw),
        np.cos(yaw),
    )
    T[:, :3, 3] = np.cumsum(rng.normal(0, 0.003, (n, 3)), axis=0)
    return Trajectory(np.arange(n) / 30.0, T)


def _shrunk_sideways(gt: Trajectory, x_share: float, units: float) -> Trajectory:
    """The same turns, each step in its camera's x kept at ``x_share``, in map ``units``."""
    T = gt.T_world_cam.copy()
    for i in range(1, len(T)):
        step = np.linalg.inv(gt.T_world_cam[i - 1]) @ gt.T_world_cam[i]
        step[0, 3] *= x_share
        T[i] = T[i - 1] @ step
    T[:, :3, 3] *= units
    return Trajectory(gt.timestamps, T)


def test_a_run_that_takes_half_of_each_sideways_step_has_half_the_x_slope():
    gt = _walk()
    whole = translation_axes(_shrunk_sideways(gt, 1.0, 4.0), gt, frames=1)
    assert whole.metres_per_unit == pytest.approx(0.25)
    assert np.allclose(whole.slope, 1.0) and np.allclose(whole.correlation, 1.0)
    half = translation_axes(_shrunk_sideways(gt, 0.5, 4.0), gt, frames=1)
    assert half.slope[0] / half.slope[1] == pytest.approx(0.5)
    assert half.slope[1] == pytest.approx(half.slope[2])
    assert half.run_rms[0] / half.true_rms[0] == pytest.approx(half.slope[0], rel=1e-6)
    assert half.steps == 199


def test_too_few_poses_in_the_ground_truths_clock_is_an_error():
    gt = _walk()
    late = Trajectory(gt.timestamps + 100.0, gt.T_world_cam)
    with pytest.raises(EvaluationError, match="0 of 200 poses have a true pose"):
        translation_axes(late, gt)
