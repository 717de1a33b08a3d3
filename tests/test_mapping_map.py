"""Map bookkeeping (ids, observations, release and culling of keyframes) and triangulation."""

from __future__ import annotations

import numpy as np

from pyvslam.config import MappingConfig
from pyvslam.geometry import invert, project_world
from pyvslam.mapping.keyframes import cull_recent_points, cull_redundant_keyframes, need_keyframe
from pyvslam.mapping.map import Map
from pyvslam.mapping.triangulation import triangulate_pair
from pyvslam.types import Keypoints

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _kps(uv: np.ndarray, desc: np.ndarray) -> Keypoints:
    n = len(uv)
    return Keypoints(
        uv.astype(np.float32),
        np.full(n, 31, np.float32),
        np.zeros(n, np.int32),
        np.zeros(n, np.float32),
        np.ones(n, np.float32),
        desc,
    )


def _keyframe(the_map, index, T_wc, uv, desc, point_ids=None):
    pids = np.full(len(uv), -1, np.int64) if point_ids is None else point_ids
    return the_map.add_keyframe(index, float(index), T_wc, _kps(uv, desc), uv, pids)


def test_ids_are_never_reused_and_removal_clears_observations():
    m = Map(capacity=4)
    ids = m.add_points(np.zeros((3, 3)), np.zeros((3, 32), np.uint8), 0, n_obs=1)
    assert ids.tolist() == [0, 1, 2]
    kf = _keyframe(m, 0, np.eye(4), np.zeros((3, 2)), np.zeros((3, 32), np.uint8), ids.copy())
    m.remove_points(np.array([1]))
    assert kf.point_ids.tolist() == [0, -1, 2]
    more = m.add_points(np.ones((3, 3)), np.zeros((3, 32), np.uint8), 0, n_obs=1)
    assert more.tolist() == [3, 4, 5]  # a dead point's id is not handed out again
    assert m.n_points == 5
    held = np.array([1, 3])  # e.g. a frame tracked before point 1 died
    assert m.living(held).tolist() == [-1, 3]


def test_keyframe_ids_continue_from_the_map_before():
    first = Map()
    for i in range(3):
        _keyframe(first, i, np.eye(4), np.zeros((1, 2)), np.zeros((1, 32), np.uint8))
    second = Map(first_keyframe_id=first.next_keyframe_id)
    kf = _keyframe(second, 9, np.eye(4), np.zeros((1, 2)), np.zeros((1, 32), np.uint8))
    assert [k.id for k in first.keyframes] == [0, 1, 2] and kf.id == 3


def test_every_write_but_the_counters_advances_the_generation():
    m = Map()
    desc = np.zeros((2, 32), np.uint8)
    g = m.generation
    ids = m.add_points(np.zeros((2, 3)), desc, 0, n_obs=0)
    assert m.generation > g
    kf = _keyframe(m, 0, np.eye(4), np.zeros((2, 2)), desc, ids.copy())
    g = m.generation
    m.count_tracking(ids, ids[:1])
    assert (
        m.generation == g and m.visible[ids].tolist() == [2, 2] and m.found[ids].tolist() == [2, 1]
    )
    m.set_keyframe_pose(kf, np.eye(4))
    assert m.generation > g


def test_released_keyframes_keep_their_pose_and_orphans_die():
    m = Map()
    desc = np.zeros((2, 32), np.uint8)
    ids = m.add_points(np.zeros((2, 3)), desc, 0, n_obs=0)
    old = _keyframe(m, 0, np.eye(4), np.zeros((2, 2)), desc, ids.copy())
    T = np.eye(4)
    T[0, 3] = 1.0
    _keyframe(m, 1, T, np.zeros((2, 2)), desc, np.array([ids[0], -1]))
    m.release_old_keyframes(keep=1)
    assert not old.has_data and np.array_equal(old.T_world_cam, np.eye(4))
    assert m.alive[ids[0]] and not m.alive[ids[1]]  # point 1 was only seen by the old one
    assert m.n_obs[ids[0]] == 1


def test_triangulation_recovers_points_seen_by_two_keyframes():
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), rng.uniform(4, 10, 200)]
    desc = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    T_b = np.eye(4)
    T_a = np.eye(4)
    T_a[:3, 3] = [0.8, 0.0, 0.3]  # camera a moved right and forward (T_world_cam)
    m = Map()
    uv_b, _ = project_world(invert(T_b), X, K)
    uv_a, _ = project_world(invert(T_a), X, K)
    order = rng.permutation(200)  # a lists its keypoints in another order
    kf_b = _keyframe(m, 0, T_b, uv_b, desc)
    kf_a = _keyframe(m, 1, T_a, uv_a[order], desc[order])
    n = triangulate_pair(m, kf_a, kf_b, K, MappingConfig(), scale_factor=1.2)
    assert n >= 150
    ids = kf_a.point_ids[kf_a.point_ids >= 0]
    truth = X[order][kf_a.point_ids >= 0]
    assert np.abs(m.xyz[ids] - truth).max() < 1e-6
    assert np.array_equal(np.sort(kf_b.point_ids[kf_b.point_ids >= 0]), np.sort(ids))


def _pair_seeing_half_its_points(baseline: float):
    """Keyframe b sees 100 mapped points at 4-10 m (median depth 7 m) and 100 free keypoints;
    keyframe a, ``baseline`` metres to its right, sees all 200 free."""
    rng = np.random.default_rng(1)
    X = np.c_[rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), rng.uniform(4, 10, 200)]
    desc = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    T_a = np.eye(4)
    T_a[0, 3] = baseline
    m = Map()
    ids = m.add_points(X[:100], desc[:100], 0, n_obs=1)
    uv_b, _ = project_world(np.eye(4), X, K)
    uv_a, _ = project_world(invert(T_a), X, K)
    kf_b = _keyframe(m, 0, np.eye(4), uv_b, desc, np.r_[ids, np.full(100, -1)])
    kf_a = _keyframe(m, 1, T_a, uv_a, desc)
    return m, kf_a, kf_b


def test_a_partner_too_near_for_its_scene_depth_makes_no_points():
    cfg = MappingConfig(min_triangulation_angle_deg=0.0, min_baseline_depth_ratio=0.01)
    # 5 cm against a median depth of about 7 m: 0.007 of it
    m, kf_a, kf_b = _pair_seeing_half_its_points(0.05)
    assert triangulate_pair(m, kf_a, kf_b, K, cfg, scale_factor=1.2) == 0
    m, kf_a, kf_b = _pair_seeing_half_its_points(0.05)  # the same pair, any baseline allowed
    no_ratio = MappingConfig(min_triangulation_angle_deg=0.0)
    assert triangulate_pair(m, kf_a, kf_b, K, no_ratio, scale_factor=1.2) == 100
    m, kf_a, kf_b = _pair_seeing_half_its_points(0.1)  # 0.014 of it
    assert triangulate_pair(m, kf_a, kf_b, K, cfg, scale_factor=1.2) == 100


def test_keyframe_rules():
    cfg = MappingConfig(
        keyframe_min_frames=1,
        keyframe_max_frames=10,
        keyframe_tracked_ratio=0.8,
        keyframe_min_inliers=60,
    )
    assert not need_keyframe(500, 550, 3, cfg)
    assert need_keyframe(400, 550, 3, cfg)  # tracked fewer than 80% of the reference's points
    assert need_keyframe(500, 550, 10, cfg)  # too long since the last one
    assert need_keyframe(50, 55, 2, cfg)  # too few points tracked at all
    assert not need_keyframe(10, 550, 0, cfg)
    # just found again (negative: relocalized_pause_frames): only too few points make one
    assert not need_keyframe(400, 550, -3, cfg)
    assert need_keyframe(50, 550, -3, cfg)


def test_culling_removes_young_points_rarely_found():
    m = Map()
    ids = m.add_points(np.zeros((3, 3)), np.zeros((3, 32), np.uint8), 0, n_obs=3)
    m.visible[ids] = 10
    m.found[ids] = [1, 5, 9]  # 10%, 50%, 90% of the frames that should have seen them
    removed = cull_recent_points(m, 1, MappingConfig(cull_found_ratio=0.25))
    assert removed == 1 and m.alive.tolist()[:3] == [False, True, True]


def test_living_forgets_the_ids_of_dead_points():
    m = Map()
    ids = m.add_points(np.zeros((4, 3)), np.zeros((4, 32), np.uint8), 0, n_obs=1)
    m.remove_points(ids[[1, 3]])
    tracked = np.array([ids[0], -1, ids[1], ids[2], ids[3]])
    assert m.living(tracked).tolist() == [ids[0], -1, -1, ids[2], -1]
    assert tracked.tolist() == [ids[0], -1, ids[1], ids[2], ids[3]]  # a copy


def _seen_by_all(octaves: list[int]) -> Map:
    """Keyframes 0..len(octaves)-1, each seeing the same 10 points, keyframe k at pyramid level
    octaves[k]."""
    m = Map()
    ids = m.add_points(np.zeros((10, 3)), np.zeros((10, 32), np.uint8), 0, n_obs=0)
    uv = np.zeros((10, 2))
    for k, level in enumerate(octaves):
        kps = _kps(uv, np.zeros((10, 32), np.uint8))
        kps.octaves[:] = level
        m.add_keyframe(k, float(k), np.eye(4), kps, uv, ids.copy())
    return m


def test_keyframes_whose_points_three_others_see_are_culled_oldest_first():
    m = _seen_by_all([0] * 6)
    config = MappingConfig(cull_keyframe_share=0.9, cull_keyframe_observers=3)
    culled = cull_redundant_keyframes(m, config)
    # 1 has 0, 2, 3, 4, 5 beside it; 2 then 0, 3, 4, 5; 3 then 0, 4, 5; 4 only 0 and 5
    assert [kf.id for kf in culled] == [1, 2, 3]
    assert [kf.culled for kf in m.keyframes] == [False, True, True, True, False, False]
    assert [kf.has_data for kf in m.keyframes] == [True, False, False, False, True, True]
    assert all(len(kf.archive) == 10 for kf in culled)  # their landmarks stay
    assert m.n_points == 10 and m.n_obs[:10].tolist() == [3] * 10
    assert cull_redundant_keyframes(m, config) == []  # the first and the newest are kept
    assert cull_redundant_keyframes(_seen_by_all([0] * 6), MappingConfig()) == []  # off


def test_an_observer_counts_only_at_a_like_or_finer_scale():
    config = MappingConfig(cull_keyframe_share=0.9, cull_keyframe_observers=3)
    # keyframe 1 at level 0: the others see its points two levels coarser, so it stays; those
    # at level 2 see each other's at a like scale (2 first, then 3 with 0, 1 and 4 beside it)
    culled = cull_redundant_keyframes(_seen_by_all([2, 0, 2, 2, 2]), config)
    assert [kf.id for kf in culled] == [2, 3]
    # one level coarser still counts (ORB-SLAM's rule)
    culled = cull_redundant_keyframes(_seen_by_all([1, 0, 1, 1, 1]), config)
    assert [kf.id for kf in culled] == [1, 2]


def test_a_keyframe_of_which_too_few_points_are_seen_elsewhere_stays():
    m = _seen_by_all([0] * 5)
    m.remove_observations(m.keyframes[0], np.arange(2))  # points 0-1 lose two observers
    m.remove_observations(m.keyframes[4], np.arange(2))
    # keyframes 1-3: points 0-1 are seen by two others only: 80 % redundant, under 90 %
    config = MappingConfig(cull_keyframe_share=0.9, cull_keyframe_observers=3)
    assert cull_redundant_keyframes(m, config) == []
    config = MappingConfig(cull_keyframe_share=0.8, cull_keyframe_observers=3)
    assert [kf.id for kf in cull_redundant_keyframes(m, config)] == [1, 2]


def test_the_window_and_the_local_map_skip_culled_keyframes():
    m = _seen_by_all([0] * 6)
    cull_redundant_keyframes(m, MappingConfig(cull_keyframe_share=0.9))
    assert [kf.id for kf in m.recent_keyframes(2)] == [4, 5]
    assert [kf.id for kf in m.recent_keyframes(3)] == [0, 4, 5]
    m.release_old_keyframes(2)  # the last two that hold data keep it
    assert [kf.has_data for kf in m.keyframes] == [False, False, False, False, True, True]
    assert [kf.culled for kf in m.keyframes] == [False, True, True, True, False, False]
