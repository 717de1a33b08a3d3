"""ATE across map breaks: each segment aligned on its own, errors pooled, reported per segment."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pyvslam import io as pio
from pyvslam.api import RunResult, map_segments
from pyvslam.errors import EvaluationError
from pyvslam.evaluation import evaluate, evaluate_segments, split_at_times
from pyvslam.types import Trajectory

from .test_evaluation import curve_trajectory, transformed


def two_maps(noise: float = 0.0) -> tuple[Trajectory, Trajectory, float]:
    """Ground truth and an estimate whose second half is a map of another scale and origin.

    Returns (estimate, ground truth, the time the second map starts).
    """
    gt = curve_trajectory(100)
    first = transformed(gt, 0.5, noise, seed=1)
    second = transformed(gt, 3.0, noise, seed=2)
    second.T_world_cam[:, :3, 3] += [40.0, 0.0, -7.0]
    T = np.concatenate([first.T_world_cam[:50], second.T_world_cam[50:]])
    return Trajectory(gt.timestamps.copy(), T), gt, float(gt.timestamps[50])


def test_split_at_times_cuts_before_each_start():
    traj = curve_trajectory(10)
    pieces = split_at_times(traj, [0.35, 0.7, 5.0])  # 5.0 is past the end: no empty piece
    assert [len(p) for p in pieces] == [4, 3, 3]
    assert pieces[1].timestamps[0] == pytest.approx(0.4)
    assert split_at_times(traj, [0.4])[1].timestamps[0] == pytest.approx(0.4)  # at a start: after


def test_two_scales_per_segment_near_zero_where_one_sim3_is_not():
    est, gt, t_break = two_maps()
    one = evaluate(est, gt, align="sim3")
    assert one.rmse > 1.0  # one scale cannot fit maps 0.5 and 3 times the truth
    res = evaluate_segments(split_at_times(est, [t_break]), gt, frames=[(0, 49), (50, 99)])
    assert res.rmse < 1e-6
    assert [s.n_poses for s in res.segments] == [50, 50]
    assert [s.rmse for s in res.segments] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert [s.scale for s in res.segments] == pytest.approx([2.0, 1 / 3.0], rel=1e-6)
    assert (res.segments[1].first_frame, res.segments[1].last_frame) == (50, 99)
    assert res.n_matched == 100


def test_pooled_rmse_is_over_all_errors_not_a_mean_of_segment_rmses():
    est, gt, t_break = two_maps(noise=0.05)
    res = evaluate_segments(split_at_times(est, [t_break]), gt)
    parts = [evaluate(p, gt) for p in split_at_times(est, [t_break])]
    pooled = np.sqrt(np.mean(np.concatenate([p.errors for p in parts]) ** 2))
    assert res.rmse == pytest.approx(pooled, rel=1e-12)
    assert [s.rmse for s in res.segments] == pytest.approx([p.rmse for p in parts], rel=1e-12)
    assert res.rpe_rmse == pytest.approx(
        np.sqrt((49 * parts[0].rpe_rmse ** 2 + 49 * parts[1].rpe_rmse ** 2) / 98), rel=1e-12
    )


def test_a_segment_too_short_is_listed_as_skipped():
    est, gt, _ = two_maps()
    res = evaluate_segments(split_at_times(est, [gt.timestamps[98]]), gt)
    assert res.segments[1].n_poses == 2 and res.segments[1].rmse is None
    assert "expected at least 3" in res.segments[1].skipped
    assert res.n_matched == 98
    with pytest.raises(EvaluationError, match="none of the 1 segments"):
        evaluate_segments([Trajectory(est.timestamps[:2], est.T_world_cam[:2])], gt)


def test_ate_json_names_segments_and_pooling(tmp_path):
    est, gt, t_break = two_maps()
    res = evaluate_segments(split_at_times(est, [t_break]), gt, frames=[(0, 49), (50, 99)])
    path = tmp_path / "ate.json"
    pio.write_json(path, res.as_dict())
    data = json.loads(path.read_text())
    assert data["n_segments"] == 2 and "pooled" in data["pooling"]
    assert data["segments"][1]["first_frame"] == 50
    assert data["segments"][1]["first_time"] == pytest.approx(t_break)
    assert "in 2 segments" in res.summary()


def test_map_segments_from_break_frames():
    est, _, _ = two_maps()
    # frames 48-53 were lost (not posed); the new map was started at frame 52
    keep = np.r_[0:48, 54:100]
    posed = Trajectory(est.timestamps[keep], est.T_world_cam[keep])
    records = [{"index": i, "timestamp": float(t)} for i, t in enumerate(est.timestamps)]
    pieces, frames = map_segments(posed, records, [{"frame": 52, "reason": "lost"}])
    assert [len(p) for p in pieces] == [48, 46]
    assert frames == [(0, 47), (54, 99)]
    assert map_segments(posed, records, [])[1] == [(0, 99)]


def test_run_summary_counts_segments():
    est, gt, t_break = two_maps()
    res = evaluate_segments(split_at_times(est, [t_break]), gt)
    frames = [
        {"index": i, "timestamp": float(t), "state": "OK"} for i, t in enumerate(est.timestamps)
    ]
    run = RunResult("clip", "none", est, est, frames, {"reinitializations": 1}, ate=res)
    assert "2 segments" in run.summary()


def test_ablation_report_counts_segments():
    from pyvslam.ablation.report import _ate_table, _notes, make_cell, summary_rows

    def outcome(seed, rmse, n_seg):
        ate = {"rmse": rmse, "std": 0.0, "max": rmse, "min": 0.0}
        if n_seg is not None:
            ate["n_segments"] = n_seg
        return {
            "status": "ok",
            "seed": seed,
            "ate": ate,
            "frames_posed": 100,
            "fps": 1.0,
            "counts": {"LOST": 0, "reinitializations": max((n_seg or 1) - 1, 0)},
        }

    cell = make_cell(
        "clip", "none", [outcome(0, 0.1, 2), outcome(1, 0.2, 3), outcome(2, 0.3, None)]
    )
    assert (cell.segments.lo, cell.segments.median, cell.segments.hi) == (1, 2, 3)
    assert summary_rows([cell])[0]["segments_median"] == 2
    assert "| 1-3 |" in _ate_table([cell], summary_rows([cell]))[-1]
    assert any("1-3 segments" in note for note in _notes([cell]))
