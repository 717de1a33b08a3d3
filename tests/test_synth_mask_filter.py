"""The synth_mask filter: the keypoints on a synthetic clip's dense-texture mask, exactly."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from pyvslam.config import VOConfig, override
from pyvslam.datasets.synth.mask_filter import SynthMaskFilter
from pyvslam.datasets.tum import TumSequence
from pyvslam.errors import FilterError
from pyvslam.filters import make_filter
from pyvslam.odometry import VisualOdometry


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """The first 12 frames of the sweep, with dense texture (carpet, tiles) and without."""
    from pyvslam.datasets.synth import render

    root = tmp_path_factory.mktemp("synth_mask")
    return {p: render(root / p, preset=p, frames=12, seed=0) for p in ("sweep_foliage", "sweep")}


def _mask_of(folder, timestamp):
    return cv2.imread(str(folder / "mask" / f"{timestamp:.6f}.png"), cv2.IMREAD_GRAYSCALE)


def test_keep_drops_exactly_the_keypoints_whose_pixel_is_on_the_mask(clips):
    folder = clips["sweep_foliage"]
    frame = TumSequence(folder).frame(5)
    kps = VisualOdometry(TumSequence(folder).camera).prepare(frame).keypoints
    flt = SynthMaskFilter(folder)
    flt.on_frame(frame.index, frame.timestamp)
    keep = flt.keep(frame.image, kps.points_xy, kps.sizes)

    mask = _mask_of(folder, frame.timestamp)
    cols, rows = np.rint(kps.points_xy).astype(int).T
    expected = [mask[r, c] == 0 for r, c in zip(rows, cols)]
    assert keep.tolist() == expected
    assert flt.stats() == {"dropped": int((~keep).sum())}
    assert 300 < (~keep).sum() < len(kps) - 300  # the carpet and tiles hold many, not all


def test_on_a_clip_without_dense_texture_it_changes_nothing(clips):
    folder = clips["sweep"]
    seq = TumSequence(folder)

    def trajectory(flt):
        vo = VisualOdometry(seq.camera, keypoint_filter=flt)
        for frame in seq:
            vo.process(frame)
        return vo.trajectory().T_world_cam

    with_mask = trajectory(SynthMaskFilter(folder))
    assert len(with_mask) >= 6
    assert np.array_equal(with_mask, trajectory(None))


def test_a_run_calls_on_frame_for_every_frame_and_records_what_was_dropped(clips):
    import pyvslam

    folder = clips["sweep_foliage"]
    res = pyvslam.run(
        str(folder), filter="synth_mask", filter_args={"folder": str(folder)}, write=False
    )
    assert len(res.frames) == 12
    for rec in res.frames:
        assert rec["filter_stats"]["dropped"] == rec["keypoints"] - rec["kept"] > 0


def test_with_a_detection_mask_the_budget_is_spent_off_the_texture(clips):
    folder = clips["sweep_foliage"]
    seq = TumSequence(folder)
    frame = seq.frame(5)

    def kept(use_detection_mask):
        cfg = override(VOConfig(), {"features.use_detection_mask": use_detection_mask})
        vo = VisualOdometry(seq.camera, cfg, keypoint_filter=SynthMaskFilter(folder))
        return len(vo.prepare(frame).keypoints)

    budget = VOConfig().features.n_features
    assert kept(True) > 0.9 * budget
    assert kept(True) > kept(False) + 300


def test_make_filter_knows_it_by_name(clips):
    flt = make_filter("synth_mask", {"folder": str(clips["sweep"])})
    assert isinstance(flt, SynthMaskFilter)
    with pytest.raises(FilterError, match="folder="):
        make_filter("synth_mask", {})


def test_bad_folders_and_frames_are_clear_errors(clips, tmp_path):
    with pytest.raises(FilterError, match="rgb.txt not found"):
        SynthMaskFilter(tmp_path)
    broken = tmp_path / "broken"
    shutil.copytree(clips["sweep"], broken)
    lost = sorted((broken / "mask").iterdir())[3]
    lost.unlink()
    with pytest.raises(FilterError, match=lost.name):
        SynthMaskFilter(broken)

    flt = SynthMaskFilter(clips["sweep"])
    image = np.zeros((480, 640), np.uint8)
    with pytest.raises(FilterError, match="before on_frame"):
        flt.keep(image, np.zeros((1, 2), np.float32), np.ones(1, np.float32))
    with pytest.raises(FilterError, match="no mask for frame 7"):
        flt.on_frame(7, 12.5)
    flt.on_frame(0, TumSequence(clips["sweep"]).frame(0).timestamp)
    with pytest.raises(FilterError, match="the image 320x240"):
        flt.keep(np.zeros((240, 320), np.uint8), np.zeros((1, 2), np.float32), np.ones(1))
