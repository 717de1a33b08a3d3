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


def test_a_scene_cut_reinitializes_and_records_the_break(clip, shared_data):
    from pyvslam.datasets import open_sequence

    seq, frames = clip
    other = open_sequence("KITTI/06", data_root=shared_data)  # same camera size, another street
    images = [f.image for f in frames[:15]] + [other.frame(i).image for i in range(20)]
    vo = VisualOdometry(seq.camera)
    results = [vo.process(Frame(i, 0.1 * i, im)) for i, im in enumerate(images)]
    limit = vo.config.tracking.lost_frames_before_reinit
    assert vo.counts["reinitializations"] == 1
    assert vo.breaks == [{"frame": 15 + limit, "reason": f"lost for {limit} frames"}]
    assert vo.counts["REINITIALIZED"] == 1
    assert all(r.state == TrackState.OK for r in results[-5:])
    traj = vo.trajectory()
    assert np.all(np.diff(traj.timestamps) > 0) and len(traj) >= 25


class _RightHalfOnly:
    """A filter that tells the detector to skip the left half, and records what it is shown."""

    name = "right_half"

    def __init__(self):
        self.min_x = np.inf

    def detection_mask(self, image):
        mask = np.zeros(image.shape, np.uint8)
        mask[:, image.shape[1] // 2 :] = 255
        return mask

    def keep(self, image, points_xy, sizes):
        self.min_x = min(self.min_x, float(points_xy[:, 0].min()))
        return np.ones(len(points_xy), dtype=bool)


def test_detection_mask_is_used_only_when_the_config_asks(clip):
    from pyvslam.config import VOConfig, override

    seq, frames = clip
    width = frames[0].image.shape[1]
    for use, expect_left in ((False, True), (True, False)):
        flt = _RightHalfOnly()
        cfg = override(VOConfig(), {"features.use_detection_mask": use})
        r = VisualOdometry(seq.camera, cfg, keypoint_filter=flt).process(frames[0])
        # the budget, less the repeated-texture keypoints whose replacements had twins too
        assert cfg.features.n_features - r.n_repeated <= r.n_keypoints <= cfg.features.n_features
        assert (flt.min_x < width / 2 - 20) == expect_left


class _BadDetectionMask(_RightHalfOnly):
    name = "bad_detection_mask"

    def detection_mask(self, image):
        return np.ones(image.shape, bool)


def test_a_wrong_detection_mask_raises_naming_the_filter(clip):
    from pyvslam.config import VOConfig, override
    from pyvslam.errors import FilterError

    seq, frames = clip
    cfg = override(VOConfig(), {"features.use_detection_mask": True})
    vo = VisualOdometry(seq.camera, cfg, keypoint_filter=_BadDetectionMask())
    with pytest.raises(FilterError, match="bad_detection_mask"):
        vo.process(frames[0])
