"""The threaded front end (``prepared_frames``) gives exactly the plain loop's results.

Runs on the demo clip shipped in data/, so it runs on a fresh clone too.
"""

from __future__ import annotations

import contextlib
import threading

import numpy as np
import pytest

from pyvslam.errors import DatasetError, FilterError
from pyvslam.odometry import PreparedFrame, VisualOdometry, prepared_frames
from semantic_filter import GgcmFilter

FRAMES = 40


@pytest.fixture(scope="module")
def demo():
    from pyvslam.datasets import open_sequence

    return open_sequence(None)


def run(seq, threaded, keypoint_filter=None, read=None, frames=FRAMES):
    vo = VisualOdometry(seq.camera, keypoint_filter=keypoint_filter, seed=3)
    records = []
    with contextlib.closing(
        prepared_frames(vo, read or seq.frame, range(frames), threaded=threaded)
    ) as it:
        for index, prepared in it:
            if isinstance(prepared, DatasetError):
                records.append((index, "skipped"))
                continue
            r = vo.process(prepared)
            records.append(
                (r.index, r.state.name, r.n_keypoints, r.n_kept, r.n_inliers, r.filter_stats)
            )
    return vo, records


def _workers_alive() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith("pyvslam-")]


def test_threaded_front_end_equals_plain_loop(demo):
    plain, plain_records = run(demo, threaded=False)
    threaded, threaded_records = run(demo, threaded=True)
    assert threaded_records == plain_records
    assert np.array_equal(threaded.trajectory().T_world_cam, plain.trajectory().T_world_cam)
    assert len(plain.trajectory()) >= FRAMES - 10  # it tracked: the comparison means something
    assert not _workers_alive()


def test_threaded_with_a_filter_keeps_its_per_frame_stats(demo):
    _, plain = run(demo, threaded=False, keypoint_filter=GgcmFilter(), frames=20)
    _, threaded = run(demo, threaded=True, keypoint_filter=GgcmFilter(), frames=20)
    assert threaded == plain
    assert any(rec[3] < rec[2] for rec in plain)  # the filter dropped keypoints somewhere
    assert all(rec[5] is not None for rec in plain)


def test_process_accepts_a_frame_or_a_prepared_frame(demo):
    a = VisualOdometry(demo.camera, seed=1)
    b = VisualOdometry(demo.camera, seed=1)
    for i in range(12):
        frame = demo.frame(i)
        prepared = b.prepare(frame)
        assert isinstance(prepared, PreparedFrame)
        ra, rb = a.process(frame), b.process(prepared)
        assert (ra.state, ra.n_keypoints, ra.n_inliers) == (rb.state, rb.n_keypoints, rb.n_inliers)
    assert np.array_equal(a.trajectory().T_world_cam, b.trajectory().T_world_cam)


def test_unreadable_frame_is_yielded_in_its_place(demo):
    def read(index):
        if index == 5:
            raise DatasetError("frame 5: corrupt PNG")
        return demo.frame(index)

    _, records = run(demo, threaded=True, read=read, frames=10)
    assert [r[0] for r in records] == list(range(10))
    assert records[5] == (5, "skipped")
    assert all(r[1] != "skipped" for i, r in enumerate(records) if i != 5)


class _BadOnFrame:
    name = "bad_on_7"

    def __init__(self):
        self.calls = 0

    def keep(self, image, points_xy, sizes):
        self.calls += 1
        if self.calls == 8:  # the 8th frame: a mask of the wrong length
            return np.ones(len(points_xy) + 1, bool)
        return np.ones(len(points_xy), bool)


def test_filter_error_is_raised_at_its_frame_and_workers_stop(demo):
    vo = VisualOdometry(demo.camera, keypoint_filter=_BadOnFrame(), seed=0)
    done = []
    frames = prepared_frames(vo, demo.frame, range(20))
    with pytest.raises(FilterError, match="bad_on_7"), contextlib.closing(frames):
        for index, prepared in frames:
            vo.process(prepared)
            done.append(index)
    assert done == list(range(7))  # frames 0..6 were tracked, frame 7 raised
    assert not _workers_alive()


def test_closing_early_stops_the_workers(demo):
    vo = VisualOdometry(demo.camera, seed=0)
    it = prepared_frames(vo, demo.frame, range(50))
    index, prepared = next(it)
    assert index == 0 and prepared.frame.index == 0
    it.close()
    assert not _workers_alive()


def test_run_json_counts_the_repeated_keypoints_of_each_frame(demo, tmp_path):
    """run.json's "repeated" is what detection left out on that frame; 0 with the check off."""
    import json

    import pyvslam
    from pyvslam.config import FeatureConfig
    from pyvslam.frontend.features import OrbExtractor

    pyvslam.run(None, out=tmp_path / "on", max_frames=4, evaluate=False)
    frames = json.loads((tmp_path / "on" / "run.json").read_text())["frames"]
    extractor = OrbExtractor(FeatureConfig())
    expected = [extractor.detect_distinct(demo.frame(i).image)[1] for i in range(4)]
    assert [f["repeated"] for f in frames] == expected
    assert all(n > 0 for n in expected)
    pyvslam.run(
        None,
        out=tmp_path / "off",
        max_frames=4,
        evaluate=False,
        config={"features": {"twin_hamming": 0}},
    )
    frames = json.loads((tmp_path / "off" / "run.json").read_text())["frames"]
    assert [f["repeated"] for f in frames] == [0, 0, 0, 0]
    assert [f["keypoints"] for f in frames] == [2000] * 4
