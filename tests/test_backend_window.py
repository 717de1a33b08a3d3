"""The local window: which keyframes and points enter, and what is written back into the map."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pyvslam.backend.window import apply_window, build_window, solve_window
from pyvslam.config import VOConfig
from pyvslam.errors import MapError
from pyvslam.geometry import invert, project_world
from pyvslam.mapping.local_mapper import LocalMapper
from pyvslam.mapping.map import Map
from pyvslam.types import Keypoints

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _pose(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def _scene(seed: int = 0):
    """Four keyframes 0.2 m apart along x; 60 points seen by all, 20 by keyframes 0 and 3 only
    (so 3 and 0 share 80, 1 and 2 share 60 with 3), 5 seen by keyframe 3 alone."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-2, -1.5, 4], [2, 1.5, 8], (85, 3))
    m = Map()
    ids = m.add_points(X, np.zeros((85, 32), np.uint8), 0, n_obs=0)
    seen_by = [np.r_[0:80], np.r_[0:60], np.r_[0:60], np.r_[0:85]]
    kfs = []
    for i, sel in enumerate(seen_by):
        T_wc = _pose(0.2 * i)
        uv, _ = project_world(invert(T_wc), X[sel], K)
        n = len(sel)
        kps = Keypoints(
            uv.astype(np.float32), np.full(n, 31, np.float32), np.zeros(n, np.int32),
            np.zeros(n, np.float32), np.ones(n, np.float32), np.zeros((n, 32), np.uint8),
        )  # fmt: skip
        kfs.append(m.add_keyframe(i, float(i), T_wc, kps, uv, ids[sel].copy()))
    return m, kfs, X


def _config(**backend) -> VOConfig:
    """The covisibility window unless told otherwise."""
    cfg = VOConfig()
    backend = {"window": "covisibility", **backend}
    return dataclasses.replace(cfg, backend=dataclasses.replace(cfg.backend, **backend))


def test_the_window_optimizes_the_covisible_keyframes_and_fixes_the_other_observers():
    m, kfs, _ = _scene()
    mapper = LocalMapper(K, _config(window_size=2, min_covisible=15, fixed_keyframes=1))
    window = mapper._window(m)
    # keyframe 3's strongest neighbour is 0 (80 shared points): 3 and 0 are optimized, 1 and 2
    # observe their points and are held fixed
    assert [kf.id for kf in window.keyframes] == [0, 1, 2, 3]
    assert window.problem.fixed.tolist() == [False, True, True, False]
    assert len(window.point_ids) == 85  # every living point of the optimized keyframes
    # the five points only keyframe 3 sees are in the problem (the optimizer leaves them out)
    assert len(window.obs_kf) == 80 + 60 + 60 + 85


def test_a_young_map_fixes_its_oldest_keyframes_for_the_gauge():
    m, kfs, _ = _scene()
    for kind in ("covisibility", "recent"):
        cfg = _config(window=kind, window_size=8, fixed_keyframes=2)
        window = LocalMapper(K, cfg)._window(m)
        assert window.problem.fixed.tolist() == [True, True, False, False], kind


def test_the_recent_window_is_the_last_keyframes_with_all_their_points():
    m, kfs, _ = _scene()
    window = LocalMapper(K, _config(window="recent", window_size=3, fixed_keyframes=1))._window(m)
    assert [kf.id for kf in window.keyframes] == [1, 2, 3]
    assert window.problem.fixed.tolist() == [True, False, False]
    assert len(window.point_ids) == 85 and len(window.obs_kf) == 60 + 60 + 85


def test_apply_writes_poses_removes_outliers_and_keeps_single_view_observations():
    m, kfs, X = _scene()
    bad = 7
    kfs[3].uv[bad] += 40.0  # a gross mismatch in the newest keyframe
    m.set_keyframe_pose(kfs[3], _pose(0.62))  # 2 cm off
    mapper = LocalMapper(K, _config(window_size=8, fixed_keyframes=2))
    window = mapper._window(m)
    res = solve_window(window)
    stats = apply_window(m, window, res)
    assert stats.n_outliers == 1 and stats.n_not_in_graph == 5
    assert kfs[3].point_ids[bad] == -1  # the outlier observation is gone
    assert (kfs[3].point_ids[80:85] >= 0).all()  # single-view observations stay
    assert abs(kfs[3].T_world_cam[0, 3] - 0.6) < 2e-3


def test_a_window_of_a_map_that_changed_is_refused():
    m, kfs, _ = _scene()
    window = LocalMapper(K, _config())._window(m)
    res = solve_window(window)
    m.add_points(np.zeros((1, 3)), np.zeros((1, 32), np.uint8), 3, n_obs=0)
    with pytest.raises(MapError, match="changed"):
        apply_window(m, window, res)


def test_build_window_needs_a_fixed_and_a_free_keyframe():
    m, kfs, _ = _scene()
    cfg = VOConfig().backend
    assert build_window(kfs, np.ones(4, bool), m.xyz, m.generation, K, cfg, 1.2) is None
    assert build_window(kfs, np.zeros(4, bool), m.xyz, m.generation, K, cfg, 1.2) is None
    assert build_window(kfs[:1], np.ones(1, bool), m.xyz, m.generation, K, cfg, 1.2) is None


def test_every_second_keyframe_counts_the_keyframes_of_this_map_only():
    """After a reinitialization the cadence starts again with the new map's own keyframes."""
    mapper = LocalMapper(K, _config(every_keyframes=2, deferred_s=0.0, helper_process=False))
    for n_kfs, expect in ((4, 1), (3, 0)):
        m, kfs, _ = _scene()
        m.keyframes[n_kfs:] = []  # a map with n_kfs keyframes before the new one
        newest = kfs[3]
        before = mapper.windows
        timings = {"ba": 0.0}
        mapper.insert_keyframe(
            m, 9, 9.0, newest.T_world_cam, newest.keypoints, newest.uv, newest.point_ids, timings
        )
        assert mapper.windows - before == expect, n_kfs
