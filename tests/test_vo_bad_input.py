"""Bad input mid-sequence gives counted states, never a traceback, and the run goes on."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.odometry import VisualOdometry
from pyvslam.types import Frame, TrackState

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def clip(shared_data):
    from pyvslam.datasets import open_sequence

    seq = open_sequence("KITTI/07", data_root=shared_data)
    return seq, [seq.frame(i) for i in range(30)]


def _with_image(frame: Frame, image: np.ndarray) -> Frame:
    return Frame(index=frame.index, timestamp=frame.timestamp, image=image)


def test_black_frames_before_initialization_are_not_initialized(clip):
    seq, frames = clip
    vo = VisualOdometry(seq.camera)
    black = np.zeros_like(frames[0].image)
    results = [vo.process(_with_image(f, black)) for f in frames[:3]]
    results += [vo.process(f) for f in frames[3:15]]
    assert [r.state for r in results[:3]] == [TrackState.NOT_INITIALIZED] * 3
    assert all(r.n_keypoints == 0 for r in results[:3])
    assert any(r.state == TrackState.OK for r in results[3:])


def test_black_and_blank_frames_mid_sequence_are_lost_then_recovered(clip):
    seq, frames = clip
    vo = VisualOdometry(seq.camera)
    bad = {12: 0, 13: 255, 14: 0}  # black, white, black
    results = []
    for f in frames:
        image = np.full_like(f.image, bad[f.index]) if f.index in bad else f.image
        results.append(vo.process(_with_image(f, image)))
    assert [results[i].state for i in bad] == [TrackState.LOST] * 3
    assert all(results[i].T_world_cam is None for i in bad)
    assert vo.counts["LOST"] == 3
    after = [r.state for r in results[15:]]
    assert after[0] in (TrackState.RELOCALIZED, TrackState.REINITIALIZED, TrackState.LOST)
    assert sum(s in (TrackState.OK, TrackState.RELOCALIZED) for s in after) >= 12
    assert vo.counts["relocalizations"] + vo.counts["reinitializations"] >= 1


def test_frozen_frame_mid_sequence_keeps_tracking(clip):
    seq, frames = clip
    vo = VisualOdometry(seq.camera)
    results = []
    for f in frames:
        image = frames[19].image if f.index == 20 else f.image  # the camera froze for one frame
        results.append(vo.process(_with_image(f, image)))
    ok = [r.state for r in results[10:]]
    assert all(s == TrackState.OK for s in ok)
    # The frozen frame sits where its twin was (the motion model is not trusted blindly).
    jump = np.linalg.norm(results[20].T_world_cam[:3, 3] - results[19].T_world_cam[:3, 3])
    step = np.linalg.norm(results[19].T_world_cam[:3, 3] - results[18].T_world_cam[:3, 3])
    assert jump < 0.1 * step


def test_too_few_features_is_a_state_not_an_error(clip):
    seq, frames = clip
    vo = VisualOdometry(seq.camera)
    for f in frames[:10]:
        vo.process(f)
    flat = np.full_like(frames[10].image, 128)
    flat[100:110, 100:110] = 0  # one dark square: a handful of corners only
    r = vo.process(_with_image(frames[10], flat))
    assert r.state == TrackState.LOST
    assert r.n_kept < vo.config.features.min_keypoints
