"""Bundle adjustment in the helper process (pyvslam.backend.helper) gives the in-process result.

Runs on the demo clip and a synthetic window, so it runs on a fresh clone too.
"""

from __future__ import annotations

import logging
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from pyvslam.backend import helper as helper_module
from pyvslam.backend.bundle_adjustment import BAProblem, bundle_adjust
from pyvslam.backend.helper import BundleAdjustHelper, shared_helper
from pyvslam.backend.synthetic import make_window
from pyvslam.config import VOConfig, override
from pyvslam.errors import BackendError
from pyvslam.odometry import VisualOdometry


@pytest.fixture()
def helper():
    h = BundleAdjustHelper()
    h.start()
    assert h.wait_ready(30), "the helper process did not start"
    yield h
    h.close()


def test_helper_result_equals_in_process_bit_for_bit(helper):
    problem = make_window(1, n_kf=6, n_points=300, obs_per_point=3.0, outlier_ratio=0.05).problem
    options = {"huber_px": 2.0, "max_iterations": 5, "gate_px": 8.0}
    here = bundle_adjust(problem, **options)
    there = helper.solve(problem, **options)
    assert there is not None and helper.windows == 1 and helper.cpu_seconds > 0
    for name in ("T_world_cam", "points_xyz", "obs_inlier", "point_valid"):
        assert np.array_equal(getattr(there, name), getattr(here, name)), name
    assert (there.iterations, there.final_error) == (here.iterations, here.final_error)


def test_helper_log_lines_reach_the_parent_logger(helper, caplog):
    empty = BAProblem(
        K=np.eye(3),
        T_world_cam=np.eye(4)[None].repeat(2, 0),
        fixed=np.array([True, False]),
        points_xyz=np.zeros((0, 3)),
        obs_kf=np.zeros(0, np.int64),
        obs_point=np.zeros(0, np.int64),
        obs_uv=np.zeros((0, 2)),
        obs_sigma=np.zeros(0),
    )
    with caplog.at_level(logging.WARNING, logger="pyvslam.backend.bundle_adjustment"):
        res = helper.solve(empty)
    assert res is not None and res.iterations == 0
    assert any("no observation survived gating" in r.getMessage() for r in caplog.records)


def test_a_dead_helper_falls_back_to_in_process(helper, caplog):
    helper._proc.kill()
    helper._proc.wait()
    problem = make_window(2, n_kf=4, n_points=100, obs_per_point=3.0).problem
    with caplog.at_level(logging.WARNING, logger=helper_module.__name__):
        assert helper.solve(problem) is None
    assert helper.failed and "died" in caplog.text
    assert helper.solve(problem) is None  # a fresh helper starts, not ready yet: in-process
    assert helper.restarts == 1 and not helper.failed
    assert helper.wait_ready(30)
    assert helper.solve(problem) is not None  # the replacement serves


def test_a_hung_helper_is_a_clear_error_and_is_replaced(helper):
    problem = make_window(2, n_kf=4, n_points=100, obs_per_point=3.0).problem
    os.kill(helper._proc.pid, signal.SIGSTOP)  # an optimizer that never answers
    with pytest.raises(BackendError, match="no answer within 0.5 s"):
        helper.solve(problem, timeout_s=0.5)
    assert helper.failed and helper._proc is None
    helper.start()
    assert helper.wait_ready(30) and helper.solve(problem, timeout_s=30) is not None


def test_the_helper_process_does_not_change_the_environment(helper):
    environ = Path(f"/proc/{helper._proc.pid}/environ")
    if not environ.exists():
        pytest.skip("no /proc here")
    child = dict(item.split("=", 1) for item in environ.read_text().split("\0") if "=" in item)
    assert child.get("PYTHONPATH") == os.environ.get("PYTHONPATH")


def test_an_odometry_starts_no_process_until_it_optimizes_and_close_lets_go():
    from pyvslam.datasets import open_sequence

    seq = open_sequence(None)
    shared = shared_helper()
    shared.close()
    shared.users = 0  # odometries of earlier tests that were never closed still count
    with VisualOdometry(seq.camera) as vo:
        assert vo.mapper._helper is None  # constructing it started nothing
        i = 0
        while vo.map is None:  # until the first map's bundle adjustment
            vo.process(seq.frame(i))
            i += 1
        started = vo.mapper._helper
        assert started is not None and started.users >= 1
    assert vo.mapper._helper is None and started.users == 0 and started._proc is None


def test_not_ready_yet_means_in_process():
    h = BundleAdjustHelper()  # not started: solve starts it, and it is not ready yet
    problem = make_window(3, n_kf=4, n_points=100, obs_per_point=3.0).problem
    assert h.solve(problem) is None and h.windows == 0
    h.close()


DEFERRED = {"backend.deferred_s": 100.0}  # at the next keyframe


def _run(seq, changes, frames=60, finish=True):
    from pyvslam.odometry import prepared_frames

    vo = VisualOdometry(seq.camera, override(VOConfig(), changes), seed=3)
    for _, prepared in prepared_frames(vo, seq.frame, range(frames)):
        vo.process(prepared)
    if finish:
        vo.finish()
    return vo


def test_vo_with_the_helper_equals_vo_without_it():
    from pyvslam.datasets import open_sequence

    seq = open_sequence(None)  # the demo clip
    shared = shared_helper()
    assert shared.wait_ready(30)
    before = shared.windows
    with_helper = _run(seq, {}, frames=40).trajectory().T_world_cam
    used = shared.windows
    assert used - before >= 5  # the keyframe windows went to the helper
    without = _run(seq, {"backend.helper_process": False}, frames=40).trajectory().T_world_cam
    assert shared.windows == used  # that run optimized in-process
    assert len(with_helper) >= 35 and np.array_equal(with_helper, without)


def test_deferred_ba_is_the_same_in_the_helper_and_in_process():
    from pyvslam.datasets import open_sequence

    seq = open_sequence(None)
    assert shared_helper().wait_ready(30)
    before = shared_helper().windows
    there = _run(seq, DEFERRED)
    assert shared_helper().windows - before >= 5
    here = _run(seq, {**DEFERRED, "backend.helper_process": False})
    assert np.array_equal(there.trajectory().T_world_cam, here.trajectory().T_world_cam)
    assert np.array_equal(there.map_points(), here.map_points())


def test_deferred_ba_tracks_the_demo_clip_and_finish_applies_the_last_window():
    from pyvslam.datasets import open_sequence
    from pyvslam.evaluation import evaluate

    seq = open_sequence(None)
    open_end = _run(seq, DEFERRED, finish=False)
    assert open_end.mapper.pending  # the last keyframe's window is still out
    kf_before = open_end.keyframe_trajectory().T_world_cam
    open_end.finish()
    assert open_end.mapper.pending is False
    assert not np.array_equal(open_end.keyframe_trajectory().T_world_cam, kf_before)
    traj = open_end.trajectory()
    assert len(traj) >= 55
    plain = _run(seq, {"backend.deferred_s": 0})  # each window waited for
    ate = evaluate(traj, seq.ground_truth, align="sim3").rmse
    ate_plain = evaluate(plain.trajectory(), seq.ground_truth, align="sim3").rmse
    assert ate < 0.35 and ate < 1.5 * ate_plain  # measured: 0.239 and 0.262 m


def test_a_deferred_window_is_written_before_the_first_frame_deferred_s_later():
    from pyvslam.datasets import open_sequence
    from pyvslam.odometry import prepared_frames

    seq = open_sequence(None)  # KITTI timestamps, about 0.104 s apart
    wait = 0.25
    vo = VisualOdometry(seq.camera, override(VOConfig(), {"backend.deferred_s": wait}), seed=3)
    pending_seen, keyframes, waits = 0, 0, set()
    for _, prepared in prepared_frames(vo, seq.frame, range(40)):
        r = vo.process(prepared)
        if vo.map is None or len(vo.map.keyframes) < 3:
            continue  # the two-view start optimizes at once
        keyframes += r.is_keyframe
        since = r.timestamp - vo.map.keyframes[-1].timestamp
        if since >= wait:
            assert vo.mapper.pending is False, r.index
        elif vo.mapper.pending:
            pending_seen += 1
            waits.add(round(since, 3))
    assert keyframes >= 5 and pending_seen >= keyframes
    assert max(waits) > 0.2  # windows were out over two frames


@pytest.mark.skipif(not hasattr(os, "fork"), reason="os.fork is POSIX only")
def test_a_forked_child_does_not_share_the_parents_helper(helper):
    problem = make_window(4, n_kf=5, n_points=200, obs_per_point=3.0).problem
    here = bundle_adjust(problem)
    pid = os.fork()
    if pid == 0:  # the child: its own helper (or in-process), never the parent's socket
        ok = False
        try:
            res = helper.solve(problem)  # starts the child's own helper: not ready yet, None
            ok = res is None and helper._pid == os.getpid()
            ok = ok and helper.wait_ready(30)
            res = helper.solve(problem)
            ok = ok and res is not None and np.array_equal(res.points_xyz, here.points_xyz)
            helper.close()
        finally:
            os._exit(0 if ok else 1)
    parent = helper.solve(problem)  # meanwhile, on the parent's own socket
    _, status = os.waitpid(pid, 0)
    assert os.WEXITSTATUS(status) == 0
    assert parent is not None and np.array_equal(parent.points_xyz, here.points_xyz)
