"""Regression on the real KITTI clips: the floors of the issue, determinism, the filter hook.

Each clip runs once per module (fixtures) and the tests share the runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.errors import FilterError
from pyvslam.filters import KeepAll
from pyvslam.odometry import VisualOdometry
from pyvslam.types import TrackState

pytestmark = pytest.mark.slow


def run_vo(seq, keypoint_filter=None, seed=0, frames=None):
    vo = VisualOdometry(seq.camera, keypoint_filter=keypoint_filter, seed=seed)
    n = len(seq) if frames is None else frames
    results = [vo.process(seq.frame(i)) for i in range(n)]
    return vo, results


@pytest.fixture(scope="module")
def kitti07(shared_data):
    from pyvslam.datasets import open_sequence

    seq = open_sequence("KITTI/07", data_root=shared_data)
    return (seq, *run_vo(seq))


@pytest.fixture(scope="module")
def kitti06(shared_data):
    from pyvslam.datasets import open_sequence

    seq = open_sequence("KITTI/06", data_root=shared_data)
    return (seq, *run_vo(seq))


def test_kitti07_initializes_within_ten_frames(kitti07):
    _, _, results = kitti07
    first = next(r.index for r in results if r.state != TrackState.NOT_INITIALIZED)
    assert first <= 10


def test_kitti07_poses_95_percent_of_frames(kitti07):
    seq, vo, _ = kitti07
    assert len(vo.trajectory()) >= 0.95 * len(seq)


def test_kitti07_ate_below_one_metre(kitti07):
    from pyvslam.evaluation import evaluate

    seq, vo, _ = kitti07
    ate = evaluate(vo.trajectory(), seq.ground_truth, align="sim3")
    assert ate.rmse <= 1.0


def test_kitti07_counts_match_the_states(kitti07):
    _seq, vo, results = kitti07
    for state in TrackState:
        assert vo.counts[state.name] == sum(r.state == state for r in results)
    # Each initialization also makes its first view a keyframe, after that frame's result.
    n_inits = 1 + vo.counts["reinitializations"]
    assert sum(r.is_keyframe for r in results) + n_inits == len(vo.keyframe_trajectory())
    assert np.all(np.diff(vo.trajectory().timestamps) > 0)


def test_kitti07_map_is_bounded_by_the_keyframes_kept(kitti07):
    _, vo, results = kitti07
    kept = [kf for kf in vo.map.keyframes if kf.has_data]
    assert len(kept) <= vo.config.mapping.keep_keyframes
    assert vo.map_points().shape == (results[-1].n_map_points, 3)


def test_kitti06_tracks_every_frame_after_initialization(kitti06):
    _seq, vo, results = kitti06
    first = next(i for i, r in enumerate(results) if r.state != TrackState.NOT_INITIALIZED)
    assert all(r.state == TrackState.OK for r in results[first:])
    assert not vo.breaks


def test_same_seed_gives_bit_identical_trajectory(kitti06):
    seq, vo, _ = kitti06
    again, _ = run_vo(seq)
    a, b = vo.trajectory(), again.trajectory()
    assert np.array_equal(a.timestamps, b.timestamps)
    assert np.array_equal(a.T_world_cam, b.T_world_cam)
    assert np.array_equal(vo.map_points(), again.map_points())


def test_another_seed_gives_another_run_within_the_floors(kitti06):
    # The seed orders the RANSAC samples: runs must differ (else ablation runs are copies) and
    # every one of them must still track.
    from pyvslam.evaluation import evaluate

    seq, vo, _ = kitti06
    other, _ = run_vo(seq, seed=1)
    assert not np.array_equal(vo.trajectory().T_world_cam, other.trajectory().T_world_cam)
    assert len(other.trajectory()) == len(seq)
    assert evaluate(other.trajectory(), seq.ground_truth, align="sim3").rmse < 1.0


def test_keep_all_filter_equals_no_filter(kitti06):
    seq, vo, _ = kitti06
    filtered, results = run_vo(seq, keypoint_filter=KeepAll())
    assert np.array_equal(vo.trajectory().T_world_cam, filtered.trajectory().T_world_cam)
    assert all(r.n_kept == r.n_keypoints for r in results)


class _HalfFilter:
    """Drops the left half of the image and reports how many it dropped."""

    name = "left_half"

    def __init__(self):
        self.dropped = 0

    def keep(self, image, points_xy, sizes):
        keep = points_xy[:, 0] >= image.shape[1] / 2
        self.dropped = int((~keep).sum())
        return keep

    def stats(self):
        return {"dropped": self.dropped}


def test_filter_drops_keypoints_and_reports_stats(kitti06):
    seq, _, _ = kitti06
    _, results = run_vo(seq, keypoint_filter=_HalfFilter(), frames=5)
    for r in results:
        assert r.filter_stats == {"dropped": r.n_keypoints - r.n_kept}
        assert 0 < r.n_kept < r.n_keypoints


class _WrongMask:
    name = "wrong_mask"

    def keep(self, image, points_xy, sizes):
        return np.ones(len(points_xy) - 1, dtype=bool)


def test_filter_returning_a_wrong_mask_raises_naming_it(kitti06):
    seq, _, _ = kitti06
    vo = VisualOdometry(seq.camera, keypoint_filter=_WrongMask())
    with pytest.raises(FilterError, match="wrong_mask"):
        vo.process(seq.frame(0))


def test_opencv_threads_do_not_change_the_trajectory(kitti06):
    import cv2

    seq, vo, _ = kitti06
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        single, _ = run_vo(seq)
    finally:
        cv2.setNumThreads(threads)
    assert np.array_equal(vo.trajectory().T_world_cam, single.trajectory().T_world_cam)


def test_ggcm_with_a_detection_mask_tracks_kitti06(kitti06):
    """th = 0.1, budget moved off the dropped cells: 0.095 m median over 11 seeds, none 0.106 m
    (benchmarks/RESULTS.md, "KITTI: none against ggcm:th=0.1"). Here: every frame tracked, a bound on the ATE, and the detection
    mask doing its work (``keep`` finds few keypoints left to drop)."""
    from pyvslam.config import VOConfig, override
    from pyvslam.evaluation import evaluate
    from semantic_filter import GgcmFilter

    seq, _, _ = kitti06
    cfg = override(VOConfig(), {"features.use_detection_mask": True})
    vo = VisualOdometry(seq.camera, cfg, keypoint_filter=GgcmFilter(th=0.1))
    results = [vo.process(seq.frame(i)) for i in range(len(seq))]
    assert len(vo.trajectory()) == len(seq) and not vo.breaks
    assert evaluate(vo.trajectory(), seq.ground_truth, align="sim3").rmse < 0.1
    dropped = [r.filter_stats["dropped"] / r.n_keypoints for r in results]
    assert max(dropped) < 0.25, max(dropped)
