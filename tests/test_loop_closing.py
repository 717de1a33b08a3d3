"""Loop closing end to end: a drive once round a block and over its start again, rendered with
exact truth at half KITTI's resolution (620x188, 320 frames, about 40 s to render).

Measured (seed 0): without loop closing ATE RMSE 1.459 m; with it one loop, closed at frame
306 against keyframe 5 (frame 19) once the keyframe after it found the place again, 85
inliers, ATE 0.437 m (0.30 of it; its global bundle adjustment written after the last frame,
which drifted the scale by 7 %, and the frames scaled with it), 0.431 m with the global bundle
adjustment written at once. The bounds below are the goal (at
most half the error without loop closing) and 1.5x the measured error.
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
    assert on < 0.64  # measured 0.437 m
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
    assert at_once.ate.rmse < 0.64  # measured 0.431 m
    assert later.loops[0]["frame"] == at_once.loops[0]["frame"]


def test_the_recording_shows_the_loop(runs):
    """The repeated run was recorded (``--rrd``): its loop is a line of the viewer."""
    if runs["rrd"] is None:
        pytest.skip('rerun-sdk not installed (pip install "pyvslam[viz]")')
    entities = read_rrd(runs["rrd"])
    (strips,) = entities["/world/none/loops"].values()
    assert strips == 1  # one line: the loop's two keyframes


def _look_alike(turn_deg: float):
    """A map whose keyframe 1 sees exactly what keyframe 0 saw, from 0.3 m to the side, while
    the map holds it turned by ``turn_deg`` from where it stood (its points placed from that
    pose): what the place recognizer meets where the same poster hangs on two walls."""
    from pyvslam.geometry import project, transform
    from pyvslam.mapping.map import Map
    from pyvslam.types import Keypoints

    rng = np.random.default_rng(5)
    K = np.array([[520.0, 0, 319.5], [0, 520.0, 239.5], [0, 0, 1]])
    world = np.c_[rng.uniform(-2, 2, (300, 2)), rng.uniform(3, 6, 300)]
    desc = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    stood = np.eye(4)
    stood[0, 3] = 0.3
    held = stood.copy()
    a = np.radians(turn_deg)
    held[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    the_map = Map()
    for k, (T_true, T_held) in enumerate([(np.eye(4), np.eye(4)), (stood, held)]):
        cam = transform(np.linalg.inv(T_true), world)
        uv = project(K, cam)[0]
        ids = the_map.add_points(transform(T_held, cam), desc, k, n_obs=0)
        kps = Keypoints(
            uv.astype(np.float32),
            np.full(300, 31, np.float32),
            np.zeros(300, np.int32),
            np.zeros(300, np.float32),
            np.ones(300, np.float32),
            desc,
        )
        the_map.add_keyframe(k, float(k), T_held, kps, uv, ids)
    return K, the_map, stood


@pytest.mark.parametrize(
    "turn_deg, max_turn_deg, accepted", [(20.0, 10.0, False), (20.0, 30.0, True), (5.0, 10.0, True)]
)
def test_a_loop_that_would_turn_the_camera_more_than_drift_does_is_refused(
    turn_deg, max_turn_deg, accepted
):
    """The same view, held 20 degrees off: a look-alike, refused by the default
    loop.max_turn_deg (10), accepted under 30; held 5 degrees off: a loop. An accepted loop
    puts the keyframe back where it stood (to a millimetre)."""
    from pyvslam.config import VOConfig, override
    from pyvslam.loop.closing import PlaceRecognizer

    K, the_map, stood = _look_alike(turn_deg)
    config = override(VOConfig(), {"loop.max_turn_deg": max_turn_deg})
    places = PlaceRecognizer(K, config, (640, 480), seed=0)
    for kf in the_map.keyframes:
        places.add(kf, the_map)
    match0, query = the_map.keyframes
    found = places.measure(query, match0)
    assert (found is not None) == accepted
    if accepted:
        S = found.S_world_query
        assert np.cbrt(np.linalg.det(S[:3, :3])) == pytest.approx(1.0, abs=1e-3)
        np.testing.assert_allclose(S[:3, 3], stood[:3, 3], atol=1e-3)


def test_two_loop_corrections_agree_when_they_move_the_map_alike():
    """A loop is applied once a second keyframe's correction says the same (within 3 degrees,
    10 % of scale and a tenth of the scene depth where it puts the camera)."""
    from pyvslam.geometry import sim3_matrix
    from pyvslam.loop.closing import corrections_agree

    def turn(deg):
        a = np.radians(deg)
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    centre, depth = np.array([2.0, 0.0, 1.0]), 3.0
    C = sim3_matrix(1.2, turn(5.0), np.array([0.5, 0.0, 0.0]))
    assert corrections_agree(
        C, sim3_matrix(1.21, turn(6.0), np.array([0.52, 0.0, 0.0])), centre, depth
    )
    assert not corrections_agree(
        C, sim3_matrix(1.2, turn(9.0), np.array([0.5, 0, 0])), centre, depth
    )
    assert not corrections_agree(
        C, sim3_matrix(1.4, turn(5.0), np.array([0.5, 0, 0])), centre, depth
    )
    # the same turn and scale, the camera put 0.4 m (more than 0.3 m of depth) elsewhere
    assert not corrections_agree(
        C, sim3_matrix(1.2, turn(5.0), np.array([0.9, 0, 0])), centre, depth
    )
