"""Regression on the real hand-held TUM fr1_rpy clip (30 Hz, a camera that mostly turns), run
with the ``handheld`` preset.

The bounds are about 1.5x the figures measured on the development machine (benchmarks/RESULTS.md,
"TUM fr1_rpy (real hand-held)").
"""

from __future__ import annotations

import numpy as np
import pytest

import pyvslam
from pyvslam.api import resolve_config
from pyvslam.config import override
from pyvslam.odometry import VisualOdometry

pytestmark = pytest.mark.slow

RPY = "TUM/rgbd_dataset_freiburg1_rpy"
SEEDS = (0, 1, 2, 3, 4)
INIT_FRAMES = 12  # every seed initialized by frame 7 when measured


def _gt_pose(gt, t: float) -> np.ndarray:
    return gt.T_world_cam[int(np.argmin(np.abs(gt.timestamps - t)))]


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.fixture(scope="module")
def rpy(shared_data):
    from pyvslam.datasets import open_sequence

    return open_sequence(str(shared_data / RPY))


@pytest.fixture(scope="module")
def first_maps(rpy):
    """seed -> (frame index of the second view, T_cam2_cam1 estimated, T_cam2_cam1 true)."""
    out = {}
    for seed in SEEDS:
        vo = VisualOdometry(rpy.camera, resolve_config("handheld"), seed=seed)
        for i in range(INIT_FRAMES):
            vo.process(rpy.frame(i))
        kfs = vo.keyframe_trajectory()
        if len(kfs) < 2:
            out[seed] = None
            continue
        t1, t2 = kfs.timestamps[:2]
        est = np.linalg.inv(kfs.T_world_cam[1]) @ kfs.T_world_cam[0]
        true = np.linalg.inv(_gt_pose(rpy.ground_truth, t2)) @ _gt_pose(rpy.ground_truth, t1)
        second = int(np.argmin(np.abs(rpy.timestamps - t2)))
        out[seed] = (second, est, true)
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_initializes_early_with_the_true_motion(first_maps, seed):
    got = first_maps[seed]
    assert got is not None, f"seed {seed}: no map within {INIT_FRAMES} frames"
    second, est, true = got
    assert second <= 10  # measured 5-7
    assert _angle_deg(true[:3, :3].T @ est[:3, :3]) < 1.5  # measured 0.57-0.97 deg
    cos = est[:3, 3] @ true[:3, 3] / np.linalg.norm(est[:3, 3]) / np.linalg.norm(true[:3, 3])
    assert np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) < 16.0  # measured 1.1-10.6 deg


@pytest.fixture(scope="module")
def full_run(shared_data):
    return pyvslam.run(str(shared_data / RPY), config="handheld", seed=0, write=False)


def test_whole_clip_posed_and_each_segment_accurate(full_run):
    res = full_run
    assert res.n_posed >= 270  # measured 285 of 300 (seed 0)
    assert len(res.breaks) <= 1  # measured 1 new map
    assert len(res.ate.segments) == len(res.breaks) + 1
    evaluated = [s for s in res.ate.segments if s.rmse is not None]
    assert sum(s.n_matched for s in evaluated) == res.ate.n_matched
    assert max(s.rmse for s in evaluated) < 0.048  # measured 3.2 and 2.1 cm per segment
    assert res.ate.rmse < 0.041  # measured 2.7 cm, pooled over the segments


@pytest.fixture(scope="module")
def bridged_run(shared_data):
    config = override(resolve_config("handheld"), {"tracking.bridge_frames": 15})
    return pyvslam.run(str(shared_data / RPY), config=config, seed=0, write=False)


def test_frames_turned_away_from_the_map_are_bridged_and_the_map_kept(bridged_run):
    res = bridged_run
    assert res.breaks == []  # measured: one map over the whole clip
    assert res.n_posed >= 290  # measured 294 of 300 (seed 0)
    assert 9 <= res.counts["BRIDGED"] <= 21  # measured 14 (frames 157-170)
    assert res.counts["LOST"] == 0
    # one map's scale drifts over the 10 s: the price of keeping it (measured 4.8 cm)
    assert res.ate.rmse < 0.072
