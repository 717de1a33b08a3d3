"""Sim(3) from matched points: exact recovery without noise, bounded error with noise and
outliers, and the reprojection test of ORB-SLAM's solver on two synthetic keyframes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pyvslam.errors import PyVslamError
from pyvslam.loop.sim3 import (
    ransac_sim3_3d,
    ransac_sim3_reprojection,
    sim3_from_points,
    sim3_inverse,
    sim3_matrix,
    sim3_parts,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
SCALE, ROT = 2.5, Rotation.from_rotvec([0.1, -0.3, 0.2]).as_matrix()
TRANS = np.array([0.4, -1.0, 2.0])


def _pair(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points p2 and their images p1 = s R p2 + t."""
    p2 = np.random.default_rng(seed).normal(size=(n, 3)) * [2.0, 1.0, 3.0]
    return SCALE * p2 @ ROT.T + TRANS, p2


def _angle_deg(R: np.ndarray, R_ref: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(R @ R_ref.T).magnitude()))


def test_closed_form_recovers_a_known_similarity_exactly():
    p1, p2 = _pair(30, seed=1)
    s, R, t = sim3_from_points(p2, p1)
    assert abs(s - SCALE) < 1e-9
    assert np.abs(R - ROT).max() < 1e-9
    assert np.abs(t - TRANS).max() < 1e-9
    assert abs(np.linalg.det(R) - 1.0) < 1e-12  # a rotation, never a reflection


def test_closed_form_rejects_collinear_points():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(PyVslamError, match="collinear"):
        sim3_from_points(line, line * 2)


def test_sim3_matrix_helpers_invert_and_decompose():
    S = sim3_matrix(SCALE, ROT, TRANS)
    assert np.abs(S @ sim3_inverse(S) - np.eye(4)).max() < 1e-12
    s, R, t = sim3_parts(S)
    assert abs(s - SCALE) < 1e-12 and np.abs(R - ROT).max() < 1e-12
    assert np.array_equal(t, TRANS)


def test_ransac_3d_without_noise_is_exact_to_1e6():
    p1, p2 = _pair(50, seed=2)
    est = ransac_sim3_3d(p1, p2, threshold=0.05, seed=0)
    assert est is not None and est.n_inliers == 50
    assert abs(est.scale - SCALE) < 1e-6
    assert np.abs(est.R - ROT).max() < 1e-6
    assert np.abs(est.t - TRANS).max() < 1e-6


def test_ransac_3d_with_noise_and_30_percent_outliers():
    rng = np.random.default_rng(3)
    p1, p2 = _pair(200, seed=4)
    p1 = p1 + rng.normal(scale=0.01, size=p1.shape)
    bad = rng.random(200) < 0.3
    p1[bad] = rng.uniform(-10, 10, size=(bad.sum(), 3))
    est = ransac_sim3_3d(p1, p2, threshold=0.05, seed=0)
    assert est is not None
    # Noise 1 cm against a 5 cm gate: every true match is found, and no outlier.
    assert np.array_equal(est.inliers, ~bad)
    # Measured with these seeds: |ds|/s 4.1e-5, 0.0068 deg, 1.5 mm; bounds 1.5x that.
    assert abs(est.scale / SCALE - 1) < 6e-5
    assert _angle_deg(est.R, ROT) < 0.01
    assert np.linalg.norm(est.t - TRANS) < 2.3e-3


def test_ransac_is_deterministic_per_seed():
    rng = np.random.default_rng(5)
    p1, p2 = _pair(100, seed=6)
    p1[rng.random(100) < 0.4] += 5.0
    a = ransac_sim3_3d(p1, p2, threshold=0.05, seed=7)
    b = ransac_sim3_3d(p1, p2, threshold=0.05, seed=7)
    assert a is not None and b is not None
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.matrix, b.matrix)


def test_ransac_gives_none_below_min_inliers():
    rng = np.random.default_rng(8)
    assert ransac_sim3_3d(rng.normal(size=(40, 3)), rng.normal(size=(40, 3)), 0.01) is None


def _two_keyframes(n: int, seed: int):
    """Map points in front of two cameras; keyframe 2's map is the same scene at scale 1/s."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-4, -3, 6], [4, 3, 12], size=(n, 3))  # world of keyframe 1
    T1 = np.eye(4)
    T2 = np.eye(4)
    T2[:3, :3] = Rotation.from_rotvec([0.0, 0.15, 0.0]).as_matrix()
    T2[:3, 3] = [1.0, 0.0, 0.5]
    # Keyframe 2's (drifted) map: the same points seen from camera 2, in units 1/SCALE.
    c2 = (X - T2[:3, 3]) @ T2[:3, :3] / SCALE
    X2_world = c2 @ T2[:3, :3].T + T2[:3, 3]
    return X, X2_world, T1, T2


def test_reprojection_ransac_finds_the_scale_between_two_maps():
    X1, X2, T1, T2 = _two_keyframes(150, seed=9)
    rng = np.random.default_rng(10)
    bad = rng.random(150) < 0.3
    X2 = X2.copy()
    X2[bad] += rng.normal(scale=1.0, size=(bad.sum(), 3))
    est = ransac_sim3_reprojection(X1, X2, T1, T2, K, K, seed=0)
    assert est is not None
    # S_12 maps camera 2 coordinates (units 1/SCALE) to camera 1: its scale is SCALE.
    assert abs(est.scale - SCALE) < 1e-6
    expected = T2[:3, :3]  # camera 2 to camera 1 (= world of keyframe 1)
    assert _angle_deg(est.R, expected) < 1e-6
    assert np.array_equal(est.inliers, ~bad)  # each outlier moved ~1 m: off by > 3 px


def _one_draw_at_a_time(p1, p2, threshold, iterations=300, probability=0.99, seed=0):
    """The RANSAC of ransac_sim3_3d written as a loop over single draws (the reference)."""
    from pyvslam.loop.sim3 import _iterations_needed

    n = len(p1)
    rng = np.random.default_rng(seed)
    best, best_count, needed, drawn = None, -1, iterations, 0
    while drawn < min(iterations, needed):
        drawn += 1
        pick = rng.choice(n, 3, replace=False)
        try:
            s, R, t = sim3_from_points(p2[pick], p1[pick])
        except PyVslamError:
            continue
        mask = np.linalg.norm(p1 - (s * p2 @ R.T + t), axis=1) < threshold
        if mask.sum() > best_count:
            best, best_count = mask, int(mask.sum())
            needed = _iterations_needed(best_count / n, probability, iterations)
    return best, drawn


@pytest.mark.parametrize("outliers", [0.2, 0.6, 0.85])
def test_the_batched_ransac_draws_and_picks_as_one_draw_at_a_time(outliers):
    rng = np.random.default_rng(11)
    p1, p2 = _pair(200, seed=12)
    p1 = p1 + rng.normal(scale=0.01, size=p1.shape)
    wrong = rng.random(200) < outliers
    p1[wrong] = rng.normal(size=(wrong.sum(), 3)) * 3.0
    p2[:4] = p2[0]  # some samples are degenerate
    best, drawn = _one_draw_at_a_time(p1, p2, 0.05, seed=3)
    est = ransac_sim3_3d(p1, p2, threshold=0.05, seed=3, min_inliers=3)
    assert est.iterations == drawn
    s, R, t = sim3_from_points(p2[best], p1[best])  # the refit of the same best hypothesis
    refit = np.linalg.norm(p1 - (s * p2 @ R.T + t), axis=1) < 0.05
    expected = refit if refit.sum() >= best.sum() else best
    assert np.array_equal(est.inliers, expected)
    # equal here to the last bit; another BLAS may round a stacked product in its own way
    np.testing.assert_allclose([est.scale], [s], rtol=1e-12)
    np.testing.assert_allclose(est.R, R, atol=1e-12)
    np.testing.assert_allclose(est.t, t, atol=1e-12)
