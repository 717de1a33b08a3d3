"""What place recognition writes: landmarks kept at release, revived points, a loop's and a
merge's corrections of keyframes, points and the frames tracked from them."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.atlas import PoseRecord
from pyvslam.geometry import invert, sim3_matrix, transform
from pyvslam.mapping.map import Map, landmarks
from pyvslam.types import Keypoints


def _kps(n: int, seed: int = 0) -> Keypoints:
    rng = np.random.default_rng(seed)
    return Keypoints(
        rng.uniform(0, 600, (n, 2)).astype(np.float32),
        np.full(n, 31, np.float32),
        rng.integers(0, 3, n).astype(np.int32),
        np.zeros(n, np.float32),
        np.ones(n, np.float32),
        rng.integers(0, 256, (n, 32), dtype=np.uint8),
    )


def _pose(x: float, yaw_deg: float = 0.0) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[0, 3] = x
    return T


def _map_with_points(n_kf: int = 4, n: int = 6) -> tuple[Map, np.ndarray]:
    """Keyframes 0..n_kf-1 along x; keyframe k alone sees its own n points (first_kf = k)."""
    m = Map()
    ids_per_kf = []
    for k in range(n_kf):
        T = _pose(float(k))
        xyz = transform(T, np.c_[np.linspace(-1, 1, n), np.zeros(n), np.full(n, 5.0)])
        ids = m.add_points(xyz, np.zeros((n, 32), np.uint8), k, n_obs=0)
        kps = _kps(n, k)
        m.add_keyframe(k, float(k), T, kps, kps.points_xy.astype(np.float64), ids)
        ids_per_kf.append(ids)
    return m, np.array(ids_per_kf)


def test_a_released_keyframe_keeps_its_landmarks_in_its_own_frame():
    m, ids = _map_with_points()
    before = landmarks(m, m.keyframes[0])
    m.release_old_keyframes(keep=3)
    kf = m.keyframes[0]
    assert not kf.has_data and not m.alive[ids[0]].any()  # its points were its own: orphaned
    after = landmarks(m, kf)
    np.testing.assert_array_equal(after.point_ids, ids[0])
    np.testing.assert_array_equal(after.p_cam, before.p_cam)
    np.testing.assert_allclose(after.p_cam[:, 2], 5.0)  # 5 m ahead of the keyframe
    assert m.forgotten[ids[0]].all()  # and the results still hold them
    assert len(m.surviving_points()) == ids.size


def test_revived_points_are_alive_at_their_new_place_and_not_counted_twice():
    m, ids = _map_with_points()
    m.release_old_keyframes(keep=3)
    g = m.generation
    m.revive(ids[0][:2], np.ones((2, 3)))
    assert m.alive[ids[0][:2]].all() and not m.alive[ids[0][2:]].any()
    np.testing.assert_array_equal(m.xyz[ids[0][:2]], np.ones((2, 3)))
    assert m.generation == g  # a pending window names none of them: it may still be written
    assert len(m.surviving_points()) == ids.size  # alive or forgotten, each point once


def test_a_correction_moves_keyframes_points_and_scales_archives():
    m, ids = _map_with_points()
    m.release_old_keyframes(keep=3)
    S = sim3_matrix(2.0, _pose(0.0, 30.0)[:3, :3], np.array([1.0, 2.0, 3.0]))
    before = {kf.id: kf.T_world_cam.copy() for kf in m.keyframes}
    after = {k: S @ T for k, T in before.items() if k != 3}  # keyframe 3 stays
    xyz0 = m.xyz[: ids.size].copy()
    m.correct(before, after)
    for kf in m.keyframes[:3]:
        np.testing.assert_allclose(
            kf.T_world_cam[:3, 3], transform(S, before[kf.id][None, :3, 3])[0]
        )
        R = kf.T_world_cam[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)  # rigid again
    np.testing.assert_array_equal(m.keyframes[3].T_world_cam, before[3])
    np.testing.assert_allclose(m.xyz[ids[:3].ravel()], transform(S, xyz0[ids[:3].ravel()]))
    np.testing.assert_array_equal(m.xyz[ids[3]], xyz0[ids[3]])
    # the archive is in its keyframe's frame: only the scale changes it
    np.testing.assert_allclose(m.keyframes[0].archive.p_cam[:, 2], 10.0)
    world = transform(m.keyframes[0].T_world_cam, m.keyframes[0].archive.p_cam)
    np.testing.assert_allclose(world, transform(S, xyz0[ids[0]]), atol=1e-9)


def test_the_frames_of_a_scaled_keyframe_scale_with_it():
    m, _ = _map_with_points(n_kf=1)
    kf = m.keyframes[0]
    record = PoseRecord()
    record.add_keyframe(kf)
    record.add_frame(1.5, kf, _pose(0.5, 10.0))
    S = sim3_matrix(3.0, np.eye(3), np.array([0.0, 0.0, 1.0]))
    m.correct({kf.id: kf.T_world_cam.copy()}, {kf.id: S @ kf.T_world_cam})
    record.rescale({kf.id: 3.0})
    traj = record.trajectory()
    np.testing.assert_allclose(traj.T_world_cam[1][:3, 3], [1.5, 0.0, 1.0])  # 0.5 m x 3, + 1 m
    np.testing.assert_allclose(traj.T_world_cam[1][:3, :3], _pose(0.5, 10.0)[:3, :3])
    assert invert(traj.T_world_cam[0])[2, 3] == pytest.approx(-1.0)


def test_a_merged_break_no_longer_cuts_the_trajectory():
    from pyvslam.api import map_segments
    from pyvslam.types import Trajectory

    t = np.arange(10, dtype=float)
    traj = Trajectory(t, np.tile(np.eye(4), (10, 1, 1)))
    records = [{"index": i, "timestamp": float(i)} for i in range(10)]
    cut = [{"frame": 5, "reason": "lost for 5 frames"}]
    pieces, frames = map_segments(traj, records, cut)
    assert frames == [(0, 4), (5, 9)]
    pieces, frames = map_segments(traj, records, [{**cut[0], "merged_at": 8}])
    assert frames == [(0, 9)] and len(pieces[0].timestamps) == 10


def test_a_fused_keyframe_sees_the_old_points_instead_of_its_own():
    m, ids = _map_with_points()
    m.release_old_keyframes(keep=3)  # keyframe 0's points are forgotten
    kf = m.keyframes[3]
    g = m.generation
    m.fuse(kf, np.array([0, 1]), ids[0][:2], np.full((2, 3), 7.0))
    assert kf.point_ids[:2].tolist() == ids[0][:2].tolist()
    assert m.alive[ids[0][:2]].all() and (m.n_obs[ids[0][:2]] == 1).all()
    np.testing.assert_array_equal(m.xyz[ids[0][:2]], np.full((2, 3), 7.0))
    assert not m.alive[ids[3][:2]].any()  # its own two, seen by it alone, are gone
    assert m.alive[ids[3][2:]].all() and m.generation > g


class _Answered:
    """A helper that has already optimized the window: ``collect`` gives ``res``."""

    def __init__(self, res):
        self.res = res

    def collect(self, ticket, timeout_s=None):
        return self.res


def _window(keyframes: list, seen_by: int, point_ids: np.ndarray):
    """A global adjustment's window over ``keyframes`` (the first held) whose points
    ``point_ids`` are each seen once, by keyframe ``seen_by`` (an index into them)."""
    from types import SimpleNamespace

    n = len(point_ids)
    fixed = np.zeros(len(keyframes), bool)
    fixed[0] = True
    return SimpleNamespace(
        keyframes=keyframes,
        point_ids=point_ids,
        obs_kf=np.full(n, seen_by),
        obs_kp=np.arange(n),
        problem=SimpleNamespace(
            fixed=fixed,
            obs_point=np.arange(n),
            T_world_cam=np.stack([kf.T_world_cam for kf in keyframes]),
        ),
    )


def test_a_late_global_adjustment_moves_what_was_made_meanwhile_with_its_parent():
    from types import SimpleNamespace

    from pyvslam.loop.global_ba import PendingAdjustment, finish_global_adjustment

    m, ids = _map_with_points()
    n = ids.shape[1]
    # the snapshot: keyframes 0 (fixed), 1, 2; the points of keyframe 2; one observation each
    in_window = [m.keyframes[k] for k in (0, 1, 2)]
    window = _window(in_window, 2, ids[2])
    # what the optimization made of keyframes 1 and 2 (turned, at their distances from 0)
    G1, G2 = _pose(1.0, -4.0), _pose(2.0, 10.0)
    P = m.xyz[ids[2]] + 0.25
    res = SimpleNamespace(
        T_world_cam=np.stack([in_window[0].T_world_cam, G1, G2]),
        points_xyz=P,
        point_valid=np.ones(n, bool),
        obs_outlier=np.zeros(n, bool),
        initial_error=2.0,
        final_error=1.0,
    )
    # meanwhile: keyframe 4, tracked from keyframe 2 (sees its points), with a point of its own
    kps = _kps(n, 4)
    kf4 = m.add_keyframe(4, 4.0, _pose(4.0, 5.0), kps, kps.points_xy.astype(np.float64), ids[2])
    (new_point,) = m.add_points(
        np.array([[4.0, 0.0, 5.0]]), np.zeros((1, 32), np.uint8), kf4.id, n_obs=0
    )
    before = {kf.id: kf.T_world_cam.copy() for kf in m.keyframes}
    xyz0 = m.xyz.copy()
    pending = PendingAdjustment(m, window, 0, _Answered(res), 3, {})
    stats, moves = finish_global_adjustment(pending)

    np.testing.assert_array_equal(m.keyframes[0].T_world_cam, before[0])  # held fixed
    np.testing.assert_allclose(m.keyframes[1].T_world_cam, G1, atol=1e-12)
    np.testing.assert_allclose(m.keyframes[2].T_world_cam, G2, atol=1e-12)
    np.testing.assert_array_equal(m.keyframes[3].T_world_cam, before[3])  # no parent moved
    moved = G2 @ invert(before[2])  # keyframe 4 follows its parent, keyframe 2
    np.testing.assert_allclose(kf4.T_world_cam, moved @ before[kf4.id], atol=1e-12)
    np.testing.assert_allclose(moves[kf4.id], moved, atol=1e-12)
    np.testing.assert_allclose(m.xyz[ids[2]], P)  # optimized points take the new values
    G1_move = G1 @ invert(before[1])  # keyframe 1's points move with it
    np.testing.assert_allclose(m.xyz[ids[1]], transform(G1_move, xyz0[ids[1]]), atol=1e-12)
    np.testing.assert_allclose(m.xyz[new_point], transform(moved, xyz0[None, new_point])[0])
    assert stats["keyframes"] == 3 and stats["points"] == n


def test_the_frames_of_a_map_a_global_adjustment_scaled_scale_with_it():
    from types import SimpleNamespace

    from pyvslam.atlas import Atlas
    from pyvslam.config import VOConfig
    from pyvslam.loop.global_ba import PendingAdjustment

    m, ids = _map_with_points()
    n = ids.shape[1]
    in_window = list(m.keyframes)  # keyframe 0 (at the origin) held, 1-3 optimized
    window = _window(in_window, 3, ids[3])
    # the same shape 2.2 times as large about the held keyframe's centre: the same error
    grown = np.stack([kf.T_world_cam for kf in in_window])
    grown[1:, :3, 3] *= 2.2
    res = SimpleNamespace(
        T_world_cam=grown,
        points_xyz=2.2 * m.xyz[ids[3]],
        point_valid=np.ones(n, bool),
        obs_outlier=np.zeros(n, bool),
        initial_error=2.0,
        final_error=2.0,
    )
    atlas = Atlas(np.eye(3), VOConfig(), (640, 480))
    for kf in m.keyframes:
        atlas.poses.add_keyframe(kf)
    atlas.poses.add_frame(2.5, m.keyframes[2], _pose(2.5))  # half a metre past keyframe 2
    record: dict = {}
    atlas.pending = PendingAdjustment(m, window, 0, _Answered(res), 3, record)
    assert atlas.land(2, lambda: None) is None  # not due yet
    np.testing.assert_array_equal(atlas.land(3, lambda: None), np.eye(4))

    assert record["global_ba"]["scale"] == pytest.approx(2.2, abs=1e-12)
    for kf, T in zip(m.keyframes, grown, strict=True):
        np.testing.assert_allclose(kf.T_world_cam, T, atol=1e-12)  # written as optimized
    traj = atlas.poses.trajectory()
    t, poses = traj.timestamps, traj.T_world_cam
    frame = poses[list(t).index(2.5)]
    np.testing.assert_allclose(frame[:3, 3], [2.2 * 2.5, 0, 0], atol=1e-12)  # 1.1 m past it


def test_the_frames_of_a_culled_keyframe_follow_the_next_one():
    m, _ = _map_with_points(n_kf=3)
    kf0, kf1, kf2 = m.keyframes
    record = PoseRecord()
    for kf in (kf0, kf1):
        record.add_keyframe(kf)
    record.add_frame(1.5, kf1, _pose(1.5, 5.0))
    record.add_keyframe(kf2)
    before = record.trajectory().T_world_cam
    m.release(kf1, culled=True)
    assert record.reparent([kf1], m) == 1
    np.testing.assert_allclose(record.trajectory().T_world_cam, before, atol=1e-12)
    assert [kf.id for kf in record.keyframes] == [0, 2]
    m.set_keyframe_pose(kf2, _pose(2.0, 0.0) @ _pose(0.1))  # kf2 moves 0.1 m: so do they
    moved = record.trajectory().T_world_cam
    np.testing.assert_allclose(moved[1][:3, 3] - before[1][:3, 3], [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(moved[2][:3, 3] - before[2][:3, 3], [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(moved[0], before[0])
