"""Synthetic presets with exact ground truth: ATE under 1% of the path length.

The ``*_foliage`` twins fill much of the view with carpet, tiles and ivy, where ORB's corners
repeat every few pixels; without leaving out the keypoints that have a near twin
(``features.twin_hamming``) sweep_foliage's scale collapsed from frame 21 on (21% of the path).
The clips are the 150 frames of the benchmarks (RESULTS.md). On only the first 60 frames of
sweep_foliage (1.2 m) the error is 1.1-1.8 % of the path over seeds 0-4: most of it comes from
the first frames, where this slowly turning camera gives little parallax.
"""

from __future__ import annotations

import pytest

from pyvslam.odometry import VisualOdometry

pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    "preset,frames",
    [("drive", 150), ("sweep", 150), ("drive_foliage", 150), ("sweep_foliage", 150)],
)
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
