"""Loop closing end to end: a drive once round a block and over its start again, rendered with
exact truth at half KITTI's resolution (620x188, 320 frames, about 40 s to render).

Measured (seed 0): without loop closing ATE RMSE 1.459 m; with it one loop, closed at frame
296 against keyframe 4 (frame 9), 75 inliers, ATE 0.382 m (0.26 of it; its global bundle
adjustment written after the last frame), 0.388 m with the global bundle adjustment written at
once. The bounds below are the goal (at most half the error without loop closing) and 1.5x the
measured error.
"""

from __future__ import annotations

import numpy as np
import pytest

import pyvslam
from pyvslam.datasets import synth
from tests.test_viz import _has_rerun, read_rrd


@pytest.fixture(scope="module")
def loop_drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "loop_drive_half"
    return synth.render(out, preset="loop_drive", width=620, height=188)


@pytest.fixture(scope="module")
def runs(loop_drive, tmp_path_factory):
    def go(loop: bool, rrd=None, **sets):
        config = {"loop.enabled": loop, **sets}
        return pyvslam.run(str(loop_drive), config=config, seed=0, write=False, rrd=rrd)

    rrd = tmp_path_factory.mktemp("rrd") / "loop.rrd" if _has_rerun() else None
    return {
        "on": go(True),
        "off": go(False),
        "again": go(True, rrd),
        "rrd": rrd,
        # the global bundle adjustment made here when it lands, not in the helper meanwhile
        "here": go(True, **{"backend.helper_process": False}),
        "at_once": go(True, **{"loop.global_ba_delay_frames": 0}),
    }


def test_the_loop_is_closed_once_where_the_drive_passes_its_start(runs):
    res = runs["on"]
    assert len(res.loops) == 1 and res.counts["loops"] == 1
    loop = res.loops[0]
    assert loop["frame"] >= 288  # the lap ends at frame 288 (28.8 s at 10 Hz)
    assert loop["matched_frame"] < 30  # the start of the drive
    assert loop["inliers"] >= 40 and loop["matches_by_projection"] >= 40
    assert not res.merges and not res.breaks


def test_loop_closing_halves_the_error_at_least(runs):
    on, off = runs["on"].ate.rmse, runs["off"].ate.rmse
    assert on <= 0.5 * off, (on, off)
    assert on < 0.58  # measured 0.382 m
    assert len(runs["on"].trajectory) == len(runs["off"].trajectory) == 320
    assert not runs["off"].loops and runs["off"].counts["loops"] == 0


def test_a_run_with_loop_closing_repeats_bit_for_bit(runs):
    a, b = runs["on"].trajectory, runs["again"].trajectory
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)

    def what(loops):  # all but the milliseconds the corrections took
        return [
            {k: v for k, v in loop.items() if k != "ms"}
            | {"global_ba": {k: v for k, v in loop["global_ba"].items() if k != "ms"}}
            for loop in loops
        ]

    assert what(runs["on"].loops) == what(runs["again"].loops)


def test_the_global_adjustment_lands_the_same_from_the_helper_or_from_here(runs):
    a, b = runs["on"].trajectory, runs["here"].trajectory
    np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
    assert runs["on"].loops[0]["global_ba"]["points"] > 1000  # it was made, and written


def test_a_global_adjustment_written_at_once_closes_the_loop_as_well(runs):
    at_once, later = runs["at_once"], runs["on"]
    assert len(at_once.loops) == 1 and at_once.loops[0]["global_ba"]["points"] > 1000
    assert at_once.ate.rmse <= 0.5 * runs["off"].ate.rmse, at_once.ate.rmse
    assert at_once.ate.rmse < 0.58  # measured 0.388 m
    assert later.loops[0]["frame"] == at_once.loops[0]["frame"]


def test_the_recording_shows_the_loop(runs):
    """The repeated run was recorded (``--rrd``): its loop is a line of the viewer."""
    if runs["rrd"] is None:
        pytest.skip('rerun-sdk not installed (pip install "pyvslam[viz]")')
    entities = read_rrd(runs["rrd"])
    (strips,) = entities["/world/none/loops"].values()
    assert strips == 1  # one line: the loop's two keyframes
