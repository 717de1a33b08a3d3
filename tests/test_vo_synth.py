"""Synthetic presets with exact ground truth: ATE under 1% of the path length."""

from __future__ import annotations

import pytest

from pyvslam.odometry import VisualOdometry

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("preset,frames", [("drive", 60), ("sweep", 60)])
def test_synthetic_ate_below_one_percent_of_path(tmp_path, preset, frames):
    from pyvslam.datasets.synth import render
    from pyvslam.datasets.tum import TumSequence
    from pyvslam.evaluation import evaluate

    seq = TumSequence(render(tmp_path / preset, preset=preset, frames=frames, seed=0))
    vo = VisualOdometry(seq.camera)
    for frame in seq:
        vo.process(frame)
    traj = vo.trajectory()
    assert len(traj) >= 0.9 * len(seq)
    ate = evaluate(traj, seq.ground_truth, align="sim3")
    assert ate.rmse < 0.01 * seq.ground_truth.path_length()
