"""Pose graph over Sim(3): a square loop with accumulated rotation and scale drift is bent
back towards the truth by one loop edge (GTSAM's pattern: synthetic truth, optimize, assert)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pyvslam.backend.pose_graph import correct_points, optimize_pose_graph, relative_sim3
from pyvslam.errors import PyVslamError
from pyvslam.loop.sim3 import sim3_from_points, sim3_matrix

N_SIDE = 10  # keyframes per side of the square
SIDE_M = 20.0


def _square_truth() -> np.ndarray:
    """(4 N_SIDE, 4, 4) T_world_cam round a square in the x-z plane, looking ahead.

    The camera's y axis points down (world y), so turning left is a rotation about -y.
    """
    poses = []
    for k in range(4 * N_SIDE):
        side, step = divmod(k, N_SIDE)
        yaw = side * np.pi / 2  # heading, counter-clockwise seen from above
        corner = [
            np.array([0, 0, 0]),
            np.array([0, 0, 1]),
            np.array([-1, 0, 1]),
            np.array([-1, 0, 0]),
        ][side] * SIDE_M
        ahead = np.array([-np.sin(yaw), 0.0, np.cos(yaw)])
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec([0.0, -yaw, 0.0]).as_matrix()
        T[:3, 3] = corner + ahead * SIDE_M * step / N_SIDE
        poses.append(T)
    return np.stack(poses)


def _drifted(truth: np.ndarray, yaw_bias_deg: float, scale_per_step: float) -> np.ndarray:
    """Dead reckoning from edges with a rotation bias and a shrinking scale per step."""
    bias = sim3_matrix(
        scale_per_step,
        Rotation.from_rotvec(
            [0.0, np.radians(yaw_bias_deg), np.radians(yaw_bias_deg) / 2]
        ).as_matrix(),
        np.zeros(3),
    )
    out = [truth[0]]
    for i in range(len(truth) - 1):
        out.append(out[-1] @ relative_sim3(truth[i], truth[i + 1]) @ bias)
    return np.stack(out)


def _ate_m(S_world_cam: np.ndarray, truth: np.ndarray) -> float:
    """RMSE of camera centres after the best Sim(3) alignment (monocular ATE)."""
    est, gt = S_world_cam[:, :3, 3], truth[:, :3, 3]
    s, R, t = sim3_from_points(est, gt)
    return float(np.sqrt(np.mean(np.sum((s * est @ R.T + t - gt) ** 2, axis=1))))


def _odometry_edges(S: np.ndarray) -> list:
    return [(i, i + 1, relative_sim3(S[i], S[i + 1])) for i in range(len(S) - 1)]


def test_loop_edge_removes_most_of_the_drift():
    truth = _square_truth()
    drifted = _drifted(truth, yaw_bias_deg=1.0, scale_per_step=0.99)
    last = len(truth) - 1
    loop = [(last, 0, relative_sim3(truth[last], truth[0]))]  # the loop's Sim(3), exact
    result = optimize_pose_graph(drifted, _odometry_edges(drifted), fixed=[0], loop_edges=loop)
    before, after = _ate_m(drifted, truth), _ate_m(result.S_world_cam, truth)
    # Measured: ATE 2.28 m -> 0.040 m (57.6x), edge error 84.1 -> 0.0088; bounds 1.5x looser.
    assert before > 2.0
    assert after < 0.06
    assert after < before / 38
    assert result.error_after < 1.6e-4 * result.error_before
    assert np.array_equal(result.S_world_cam[0], drifted[0])  # the fixed keyframe stays


def test_consistent_graph_stays_put():
    truth = _square_truth()
    last = len(truth) - 1
    loop = [(last, 0, relative_sim3(truth[last], truth[0]))]
    result = optimize_pose_graph(truth, _odometry_edges(truth), fixed=[0], loop_edges=loop)
    assert np.abs(result.S_world_cam - truth).max() < 1e-9
    assert np.abs(result.scales - 1.0).max() < 1e-9
    assert np.abs(result.T_world_cam - truth).max() < 1e-9


def test_correct_points_keeps_each_point_in_its_keyframe():
    rng = np.random.default_rng(0)
    before = _square_truth()[:3]
    after = np.stack(
        [
            S
            @ sim3_matrix(
                1.3, Rotation.from_rotvec(rng.normal(size=3) * 0.1).as_matrix(), rng.normal(size=3)
            )
            for S in before
        ]
    )
    X = rng.normal(size=(6, 3)) * 5
    ref = np.array([0, 1, 2, 2, 1, 0])
    moved = correct_points(X, ref, before, after)
    for p, r, q in zip(X, ref, moved, strict=True):
        local_before = np.linalg.solve(before[r], np.append(p, 1.0))
        local_after = np.linalg.solve(after[r], np.append(q, 1.0))
        assert np.abs(local_before - local_after).max() < 1e-9


def test_bad_graph_input_is_named():
    truth = _square_truth()
    with pytest.raises(PyVslamError, match="fixed keyframe"):
        optimize_pose_graph(truth, _odometry_edges(truth), fixed=[])
    with pytest.raises(PyVslamError, match=r"edge \(0, 99\)"):
        optimize_pose_graph(truth, [(0, 99, np.eye(4))])
    with pytest.raises(PyVslamError, match=r"\(K, 4, 4\)"):
        optimize_pose_graph(truth[:, :3], [])
