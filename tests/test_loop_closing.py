"""Loop closing end to end: a drive once round a block and over its start again, rendered with
exact truth at half KITTI's resolution (620x188, 320 frames, about 40 s to render).

Measured (seed 0): without loop closing ATE RMSE 1.459 m; with it one loop, closed at frame
296 against keyframe 4 (frame 9), 75 inliers, ATE 0.388 m (0.27 of it). The bounds below are
the goal (at most half the error without loop closing) and 1.5x the measured error.
"""

from __future__ import annotations

import numpy as np
import pytest

import pyvslam
from pyvslam.datasets import synth


@pytest.fixture(scope="module")
def loop_drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "loop_drive_half"
    return synth.render(out, preset="loop_drive", width=620, height=188)


@pytest.fixture(scope="module")
def runs(loop_drive):
    def go(loop: bool, seed: int = 0):
        config = {"loop.enabled": loop}
        return pyvslam.run(str(loop_drive), config=config, seed=seed, write=False)

    return {"on": go(True), "off": go(False), "again": go(True)}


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
    assert on < 0.58  # measured 0.388 m
    assert len(runs["on"].trajectory) == len(runs["off"].trajectory) == 320
    assert not runs["off"].loops and runs["off"].counts["loops"] == 0


def test_a_run_with_loop_closing_repeats_bit_for_bit(runs):
    a, b = runs["on"].trajectory, runs["again"].trajectory
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
    assert runs["on"].loops == runs["again"].loops
