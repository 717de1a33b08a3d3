"""The rotation between two frames from their keypoints (the tracker's second prediction)."""

from __future__ import annotations

import numpy as np

from pyvslam.frontend.rotation import PreviousFrame, rotated_prediction, rotation_between
from pyvslam.geometry import project, so3_exp, transform

K = np.array([[517.3, 0.0, 318.6], [0.0, 516.5, 255.3], [0.0, 0.0, 1.0]])


def _two_views(R_b_a: np.ndarray, t_b_a: np.ndarray, n: int = 400, wrong: int = 0, seed: int = 0):
    """Keypoints of random points 1-4 m in front of camera a, seen from a and from b."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(1, 4, n)]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_b_a, t_b_a
    uv_a, _ = project(K, X)
    uv_b, _ = project(K, transform(T, X))
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    desc_b = desc.copy()
    if wrong:  # the first `wrong` keypoints of b sit somewhere else (wrong matches)
        uv_b[:wrong] = rng.uniform([0, 0], [640, 480], (wrong, 2))
    return uv_a, desc, uv_b, desc_b


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def test_recovers_a_pure_rotation_despite_wrong_matches():
    R = so3_exp(np.radians([2.0, -3.0, 1.5]))
    uv_a, da, uv_b, db = _two_views(R, np.zeros(3), wrong=120)
    est, n_inl = rotation_between(uv_a, da, uv_b, db, K, threshold_px=2.0)
    assert est is not None
    assert _angle_deg(est.T @ R) < 0.01
    assert 270 <= n_inl <= 280  # the 280 right matches (a wrong one may land by chance)


def test_a_hand_held_step_gives_the_rotation_within_a_tenth_of_a_degree():
    # 5 mm sideways at 1-4 m depth: the translation's parallax is below a pixel
    R = so3_exp(np.radians([0.0, 4.0, 0.0]))
    uv_a, da, uv_b, db = _two_views(R, np.array([0.005, 0.0, 0.0]), seed=1)
    est, _ = rotation_between(uv_a, da, uv_b, db, K, threshold_px=4.0)
    assert _angle_deg(est.T @ R) < 0.1


def test_too_few_matches_give_no_rotation():
    uv_a, da, uv_b, db = _two_views(np.eye(3), np.zeros(3), n=15)
    assert rotation_between(uv_a, da, uv_b, db, K, 4.0, min_inliers=20) == (None, 0)


def test_the_prediction_turns_the_camera_about_its_centre():
    T_cw = np.eye(4)
    T_cw[:3, :3] = so3_exp(np.array([0.1, 0.2, 0.3]))
    T_cw[:3, 3] = [0.5, -0.2, 1.0]
    R = so3_exp(np.radians([0.0, 5.0, 0.0]))
    prev = PreviousFrame(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), T_cw)
    T_new = rotated_prediction(prev, R)
    centre = lambda T: -T[:3, :3].T @ T[:3, 3]
    np.testing.assert_allclose(centre(T_new), centre(T_cw), atol=1e-12)
    np.testing.assert_allclose(T_new[:3, :3], R @ T_cw[:3, :3], atol=1e-12)


def test_a_frame_the_map_cannot_pose_is_bridged_by_its_turn():
    from pyvslam.config import TrackingConfig
    from pyvslam.frontend.tracker import Tracker

    R = so3_exp(np.radians([1.0, -2.5, 0.5]))
    uv_a, da, uv_b, db = _two_views(R, np.zeros(3), wrong=100)
    T_cw = np.eye(4)
    T_cw[:3, 3] = [0.2, 0.0, -0.1]
    prev = PreviousFrame(uv_a, da, T_cw)
    tracker = Tracker(TrackingConfig(bridge_min_matches=250), K, (640, 480), 1.2)
    res = tracker.bridge(prev, uv_b, db)
    assert res.bridged and res.n_inliers == 0 and (res.point_ids == -1).all()
    assert 300 <= res.n_matches <= 310  # the 300 right matches (a wrong one may land by chance)
    assert _angle_deg(res.T_cam_world[:3, :3].T @ R @ T_cw[:3, :3]) < 0.01
    np.testing.assert_allclose(res.T_cam_world[:3, 3], R @ T_cw[:3, 3], atol=1e-3)
    # fewer homography inliers than bridge_min_matches, or no frame before: no pose
    assert (
        Tracker(TrackingConfig(bridge_min_matches=350), K, (640, 480), 1.2).bridge(prev, uv_b, db)
        is None
    )
    assert tracker.bridge(None, uv_b, db) is None
