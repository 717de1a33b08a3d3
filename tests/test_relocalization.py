"""Relocalization: a camera found again after a blackout, and a camera carried back to a place
its map saw long before (found by the keyframe database, not by the local map).

Measured on the demo clip (100 frames of KITTI 07, seed 0): uninterrupted ATE 0.245 m; with
frames 60-64 black, tracked again at frame 65, ATE 0.202 m; its images 6-11 shown again after
frame 99 are each posed within 3 mm of where the run had posed them. On the shared clip of
KITTI 07 (160 frames): 0.279 m uninterrupted, 0.238 m with frames 60-64 black, tracked at 65.
"""

from __future__ import annotations

import numpy as np
import pytest

import pyvslam
from pyvslam.datasets import open_sequence
from pyvslam.odometry import VisualOdometry
from pyvslam.types import Frame, TrackState


def test_the_demo_clip_is_found_again_after_five_black_frames():
    res = pyvslam.run(blackout="60-64", write=False)
    assert res.losses == [{"frame": 60, "frames": 5, "ended": "relocalized", "at": 65}]
    assert not res.breaks and res.counts["reinitializations"] == 0
    states = [rec["state"] for rec in res.frames]
    assert states[65] == "RELOCALIZED" and states[66] == "OK"
    assert res.ate.rmse < 0.30  # measured 0.202 m (0.245 m uninterrupted)
    assert not res.loops and not res.merges  # a drive forward: no place seen twice


def test_a_second_of_black_frames_on_the_sweep_is_searched_again_until_nothing_more_is_found(
    tmp_path_factory,
):
    from pyvslam.datasets.synth import render

    folder = render(tmp_path_factory.mktemp("sweep") / "sweep", preset="sweep", frames=240, seed=0)
    runs = {
        passes: pyvslam.run(
            folder,
            blackout="150-179",
            write=False,
            config={"loop.enabled": False, "tracking.after_loss_passes": passes},
        )
        for passes in (3, 0)
    }
    for res in runs.values():
        assert res.losses == [{"frame": 150, "frames": 30, "ended": "relocalized", "at": 180}]
        assert not res.breaks
    # one search from the prediction carried through the blackout settles beside the pose
    assert runs[0].frames[180]["inliers"] < 300  # measured 251
    assert runs[3].frames[180]["inliers"] > 700  # measured 754
    assert runs[3].ate.rmse < 0.0040  # measured 2.66 mm (2.10 mm uninterrupted)
    assert runs[0].ate.rmse > 2.0 * runs[3].ate.rmse  # measured 6.63 mm


@pytest.mark.parametrize("relocalization", [True, False])
def test_a_camera_carried_back_is_posed_where_it_was(relocalization):
    seq = open_sequence("demo")
    config = {"relocalization.enabled": relocalization}
    with VisualOdometry(seq.camera, config, seed=0) as vo:
        poses = {i: vo.process(seq.frame(i)).T_world_cam for i in range(len(seq))}
        dt = seq.timestamps[1] - seq.timestamps[0]
        again = []
        for k, i in enumerate(range(6, 12)):  # the images of frames 6-11, after frame 99
            t = float(seq.timestamps[-1] + (k + 1) * dt)
            again.append((i, vo.process(Frame(len(seq) + k, t, seq.frame(i).image))))
    if not relocalization:  # the local map is 90 frames ahead: lost, then a new map
        assert all(r.state in (TrackState.LOST, TrackState.REINITIALIZED) for _, r in again)
        assert len(vo.breaks) == 1
        return
    assert again[0][1].state == TrackState.RELOCALIZED
    assert all(r.state == TrackState.OK for _, r in again[1:])
    for i, r in again:
        assert np.linalg.norm(r.T_world_cam[:3, 3] - poses[i][:3, 3]) < 0.005  # measured < 3 mm
    assert vo.losses == [{"frame": 100, "frames": 0, "ended": "relocalized", "at": 100}]
    assert not vo.breaks


def test_kitti07_blackout_resumes_in_the_same_map(shared_data):
    whole = pyvslam.run("KITTI/07", data_root=shared_data, write=False)
    res = pyvslam.run("KITTI/07", data_root=shared_data, write=False, blackout=(60, 64))
    (loss,) = res.losses
    assert loss["frame"] == 60 and loss["ended"] == "relocalized" and loss["at"] <= 65 + 5
    assert not res.breaks and len(res.ate.segments) == 1
    assert res.ate.rmse <= 1.2 * whole.ate.rmse  # measured 0.238 m against 0.279 m
    assert res.ate.rmse < 0.36


def test_a_new_map_that_sees_an_old_place_is_merged_into_the_old_map():
    """Relocalization off: the camera carried back starts a second map, which recognizes
    the first map's keyframes and is moved, turned and scaled into its world. Measured: the
    second map starts at frame 105, is merged at frame 119, and the replayed images 11-46 are
    posed within 8 mm of where the first pass posed them (a frame's step is 32 mm)."""
    seq = open_sequence("demo")
    with VisualOdometry(seq.camera, {"relocalization.enabled": False}, seed=0) as vo:
        for i in range(len(seq)):
            vo.process(seq.frame(i))
        dt = seq.timestamps[1] - seq.timestamps[0]
        replayed = {}
        for k, i in enumerate(range(6, 60)):
            t = float(seq.timestamps[-1] + (k + 1) * dt)
            vo.process(Frame(len(seq) + k, t, seq.frame(i).image))
            replayed[i] = t
    (merge,) = vo.merges
    (cut,) = vo.breaks
    assert merge["map"] == 1 and merge["into_map"] == 0 and merge["inliers"] >= 20
    assert cut["merged_at"] == merge["frame"] and merge["frame"] < len(seq) + 30
    traj = vo.trajectory()
    pos = {float(t): T[:3, 3] for t, T in zip(traj.timestamps, traj.T_world_cam, strict=True)}
    errors = [
        np.linalg.norm(pos[replayed[i]] - pos[float(seq.timestamps[i])])
        for i in range(11, 47)
        if replayed[i] in pos
    ]
    assert len(errors) >= 30 and max(errors) < 0.012
