"""Local bundle adjustment, GTSAM's pattern: synthetic truth, perturb, optimise, check recovery."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pyvslam.backend import bundle_adjustment as ba
from pyvslam.backend.bundle_adjustment import BAProblem, bundle_adjust
from pyvslam.backend.synthetic import make_window, rotation

# 5 % of the inliers exceed ORB-SLAM's 95 % threshold by construction; the outlier-flagging test
# uses a 4-sigma threshold (false-alarm rate ~0.03 %) against outliers placed >= 5 sigma away.
CHI2_4SIGMA = 16.0


def _rotation_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _sim3(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: s, R, t minimising |dst - (s R src + t)| over (N, 3) point sets."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a**2).sum(1).mean())
    return s, R, mu_d - s * R @ mu_s


@pytest.fixture(scope="module")
def window():
    # 0.1 px noise: with anchors 0.3 m apart the scale reaching the far keyframes is
    # noise-limited (0.3 px gives ~1 cm at the last one), and the test is about the solver.
    return make_window(1, n_points=600, outlier_ratio=0.1, noise_px=0.1, rot_deg=0.1,
                       trans_m=0.01, point_m=0.01)


@pytest.fixture(scope="module")
def result(window):
    return bundle_adjust(window.problem, chi2_threshold=CHI2_4SIGMA)


def test_recovers_poses_with_two_anchors(window, result):
    T0 = window.problem.T_world_cam
    for i in np.flatnonzero(~window.problem.fixed):
        err_t = np.linalg.norm(result.T_world_cam[i, :3, 3] - window.T_true[i, :3, 3])
        err_r = _rotation_deg(result.T_world_cam[i, :3, :3], window.T_true[i, :3, :3])
        start_t = np.linalg.norm(T0[i, :3, 3] - window.T_true[i, :3, 3])
        assert err_t < 0.01 and err_r < 0.1, (i, err_t, err_r)
        assert err_t < start_t
    valid = result.point_valid
    point_err = np.linalg.norm(result.points_xyz[valid] - window.points_true[valid], axis=1)
    start_err = np.linalg.norm(window.problem.points_xyz[valid] - window.points_true[valid], axis=1)
    assert np.median(point_err) < 0.02 and np.median(point_err) < np.median(start_err)
    assert result.final_error < result.initial_error
    assert 1 <= result.iterations <= 10


def _views(obs_point: np.ndarray, obs_kf: np.ndarray, n_points: int) -> np.ndarray:
    """(P,) number of distinct keyframes observing each point."""
    pairs = np.unique(np.c_[obs_point, obs_kf], axis=0)
    return np.bincount(pairs[:, 0], minlength=n_points)


def test_flags_gross_outliers(window, result):
    p = window.problem
    # a true inlier whose only other view is an outlier is rightly dropped as single-view:
    # score the points that keep two true views
    good = ~window.outlier
    scored = _views(p.obs_point[good], p.obs_kf[good], len(p.points_xyz))[p.obs_point] >= 2
    flagged = ~result.obs_inlier & scored
    hits = (flagged & window.outlier).sum()
    assert hits / (window.outlier & scored).sum() >= 0.95  # recall
    assert hits / flagged.sum() >= 0.95  # precision
    # some outliers (5-8 sigma) pass the gate: the graph's Huber kernel and the final chi2 test
    # must catch most of them too (a two-view point can absorb part of a 5-sigma error: 12 of
    # these 15 are caught)
    in_graph = window.outlier & ba._gate(p, 8.0)[0]
    assert in_graph.sum() >= 5
    assert (~result.obs_inlier[in_graph]).mean() >= 0.75


def test_fixed_poses_come_back_bit_identical(window, result):
    fixed = window.problem.fixed
    assert fixed.sum() == 2
    assert np.array_equal(result.T_world_cam[fixed], window.problem.T_world_cam[fixed])
    assert result.T_world_cam is not window.problem.T_world_cam  # a copy, not the input


def test_single_view_points_are_excluded():
    w = make_window(2, n_points=300, outlier_ratio=0.0, single_view=40, noise_px=0.3)
    r = bundle_adjust(w.problem)
    single = np.arange(300) >= 260
    assert not r.point_valid[single].any()
    assert np.array_equal(r.points_xyz[single], w.problem.points_xyz[single])
    p = w.problem
    two_views = (_views(p.obs_point, p.obs_kf, 300) >= 2) & ~single
    assert two_views.sum() > 200
    assert r.point_valid[two_views].mean() > 0.97
    assert not r.obs_inlier[np.isin(w.problem.obs_point, np.flatnonzero(single))].any()


def test_same_input_gives_bit_identical_output():
    w = make_window(3, n_points=300, outlier_ratio=0.1)
    a, b = bundle_adjust(w.problem), bundle_adjust(w.problem)
    assert np.array_equal(a.T_world_cam, b.T_world_cam)
    assert np.array_equal(a.points_xyz, b.points_xyz)
    assert np.array_equal(a.obs_inlier, b.obs_inlier)
    assert a.final_error == b.final_error and a.iterations == b.iterations


def test_one_anchor_recovers_shape_up_to_sim3():
    w = make_window(4, n_points=400, outlier_ratio=0.05, n_fixed=1, noise_px=0.3,
                    rot_deg=0.1, trans_m=0.01, point_m=0.01)
    r = bundle_adjust(w.problem)

    def aligned_error(centres: np.ndarray) -> np.ndarray:
        s, R, t = _sim3(centres, w.T_true[:, :3, 3])
        return np.linalg.norm(s * centres @ R.T + t - w.T_true[:, :3, 3], axis=1)

    after = aligned_error(r.T_world_cam[:, :3, 3])
    before = aligned_error(w.problem.T_world_cam[:, :3, 3])
    assert after.max() < 0.005
    assert after.max() < 0.5 * before.max()


def test_all_points_gated_out_returns_input():
    w = make_window(5, n_points=100, outlier_ratio=0.0)
    p = dataclasses.replace(w.problem, obs_uv=w.problem.obs_uv + 200.0)
    r = bundle_adjust(p)
    assert np.array_equal(r.T_world_cam, p.T_world_cam)
    assert np.array_equal(r.points_xyz, p.points_xyz)
    assert r.iterations == 0 and not r.obs_inlier.any() and not r.point_valid.any()


def test_gtsam_failure_returns_input(monkeypatch):
    w = make_window(6, n_points=100, outlier_ratio=0.0)

    def fail(*args, **kwargs):
        raise RuntimeError("Indeterminant linear system detected")

    monkeypatch.setattr(ba, "_optimize", fail)
    r = bundle_adjust(w.problem)
    assert np.array_equal(r.T_world_cam, w.problem.T_world_cam)
    assert np.array_equal(r.points_xyz, w.problem.points_xyz)
    assert r.iterations == 0
    # the inliers are classified at the input estimate, as an independent computation gives
    p = w.problem
    chi2, depth = ba.reprojection(p.K, p.T_world_cam, p.points_xyz, p.obs_kf, p.obs_point,
                                  p.obs_uv, p.obs_sigma)
    assert np.array_equal(r.obs_inlier, ba._gate(p, 8.0)[0] & (chi2 < 5.991) & (depth > 0))
    assert 0 < r.obs_inlier.sum() < len(r.obs_inlier)


def test_empty_problem_is_valid_and_unchanged():
    w = make_window(7, n_points=50)
    p = dataclasses.replace(
        w.problem, obs_kf=np.zeros(0, np.int64), obs_point=np.zeros(0, np.int64),
        obs_uv=np.zeros((0, 2)), obs_sigma=np.zeros(0),
    )
    r = bundle_adjust(p)
    assert np.array_equal(r.T_world_cam, p.T_world_cam) and len(r.obs_inlier) == 0


@pytest.mark.parametrize(
    "field, make_value, message",
    [
        ("K", lambda p: p.K[:2], "shape"),
        ("T_world_cam", lambda p: p.T_world_cam[:, :3], "shape"),
        ("points_xyz", lambda p: p.points_xyz.astype(np.float32), "dtype"),
        ("fixed", lambda p: p.fixed.astype(int), "dtype"),
        ("fixed", lambda p: np.zeros_like(p.fixed), "anchor"),
        ("obs_kf", lambda p: np.r_[p.obs_kf[:-1], 8], "indices"),
        ("obs_point", lambda p: np.r_[-1, p.obs_point[1:]], "indices"),
        ("obs_uv", lambda p: np.where(np.arange(len(p.obs_uv))[:, None] == 3, np.nan, p.obs_uv),
         "non-finite"),
        ("obs_sigma", lambda p: np.r_[0.0, p.obs_sigma[1:]], "sigma"),
        ("obs_sigma", lambda p: p.obs_sigma[:-1], "shape"),
        ("T_world_cam", lambda p: p.T_world_cam * 2.0, "last row"),
        ("obs_uv", lambda p: p.obs_uv.tolist(), "numpy array"),
    ],
)
def test_invalid_problem_raises(field, make_value, message):
    p = make_window(8, n_points=50).problem
    kwargs = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    kwargs[field] = make_value(p)
    with pytest.raises(ValueError, match=message):
        BAProblem(**kwargs)


def test_rotation_helper_is_orthonormal():
    R = rotation(np.array([0.3, -0.2, 0.1]))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
