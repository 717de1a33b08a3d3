"""Tracking failures injected mid-sequence: black frames, a frozen frame, a sudden jump.

The demo clip (KITTI 07) is copied with frames substituted. A failure to track is an expected
per-frame outcome, a counted state, never an exception: the run must go on to the last frame,
record each frame's state, and its trajectory must hold a pose for every frame it tracked (and
none for a black frame, which holds nothing to track).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import pyvslam
from pyvslam import io as pio
from pyvslam.datasets.registry import demo_path
from pyvslam.errors import FilterError

DEMO = demo_path()
# The VO waits for 1.5 degrees of parallax before it initializes (about frame 5 on this clip),
# so the clean stretch is long enough to initialize and track before anything breaks.
NORMAL = list(range(12))  # demo frames 0..11 as they are
BLACK = [12, 13]  # all-zero images
FROZEN = [14, 15, 16]  # demo frame 14, three times
JUMP = list(range(17, 32))  # demo frames 64..78: the camera jumps about 50 frames ahead
N_FRAMES = JUMP[-1] + 1
TRACKED_STATES = ("OK", "RELOCALIZED", "REINITIALIZED")


def demo_image(i: int) -> np.ndarray:
    return cv2.imread(str(DEMO / "images" / f"{i:06d}.jpg"), cv2.IMREAD_GRAYSCALE)


def injected_clip(folder: Path) -> Path:
    """An image folder of N_FRAMES frames with black, frozen and jumped frames (see the constants)."""
    folder.mkdir(parents=True)
    shape = demo_image(0).shape
    for i in range(N_FRAMES):
        if i in BLACK:
            image = np.zeros(shape, np.uint8)
        elif i in FROZEN:
            image = demo_image(FROZEN[0])
        elif i in JUMP:
            image = demo_image(64 + i - JUMP[0])
        else:
            image = demo_image(i)
        cv2.imwrite(str(folder / f"{i:06d}.png"), image)
    return folder


@pytest.fixture(scope="module")
def injected_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("injected")
    images = injected_clip(root / "images")
    out = root / "out"
    result = pyvslam.run(images=images, camera=DEMO / "camera.yaml", out=out)
    return out, result


def test_run_goes_on_to_the_last_frame(injected_run):
    out, result = injected_run
    record = json.loads((out / "run.json").read_text())
    assert record["partial"] is False and result.partial is False
    assert record["frames_processed"] == record["frames_total"] == N_FRAMES
    assert [f["index"] for f in record["frames"]] == list(range(N_FRAMES))
    assert sum(record["counts"][s] for s in ("NOT_INITIALIZED", "OK", "LOST", "RELOCALIZED",
                                             "REINITIALIZED", "SKIPPED")) == N_FRAMES
    assert record["counts"]["SKIPPED"] == 0, "a black or repeated image is readable, not skipped"


def test_black_frames_are_recorded_as_untracked(injected_run):
    _out, result = injected_run
    states = {f["index"]: f["state"] for f in result.frames}
    for i in BLACK:
        assert states[i] not in TRACKED_STATES, f"black frame {i} cannot be tracked: {states[i]}"
        assert result.frames[i]["inliers"] == 0


def test_trajectory_holds_every_tracked_frame_and_no_black_one(injected_run):
    out, result = injected_run
    traj = pio.read_tum(out / "trajectory.tum")
    record = json.loads((out / "run.json").read_text())
    assert len(traj) == record["frames_posed"] == result.n_posed
    posed = {round(float(t), 6) for t in traj.timestamps}
    by_index = {f["index"]: f for f in record["frames"]}
    tracked = {round(f["timestamp"], 6) for f in record["frames"] if f["state"] in TRACKED_STATES}
    assert tracked <= posed, "a frame recorded as tracked has no pose in trajectory.tum"
    assert not posed & {round(by_index[i]["timestamp"], 6) for i in BLACK}
    assert len(posed & {round(by_index[i]["timestamp"], 6) for i in NORMAL}) >= 3, (
        "the VO should initialize and track on the clean frames before the failures"
    )
    assert np.all(np.isfinite(traj.T_world_cam))


def test_tracking_resumes_after_the_failures(injected_run):
    """After the black frames and the jump the VO starts again (relocalizes or re-initializes)."""
    out, result = injected_run
    states = [f["state"] for f in result.frames]
    after = [states[i] for i in JUMP]
    assert any(s in TRACKED_STATES for s in after), f"never tracked again after the jump: {after}"
    record = json.loads((out / "run.json").read_text())
    assert len(record["breaks"]) == record["counts"]["reinitializations"]
    assert all(0 <= b["frame"] < N_FRAMES and b["reason"] for b in record["breaks"])


class FailingFilter:
    """Keeps every keypoint, then fails on its ``fail_on``-th frame (a broken plug-in)."""

    name = "failing"

    def __init__(self, fail_on: int) -> None:
        self.fail_on, self.calls = fail_on, 0

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.calls == self.fail_on:
            raise FilterError(f"{self.name}: injected failure on call {self.calls}")
        return np.ones(len(points_xy), dtype=bool)


def test_an_error_mid_run_keeps_what_was_computed(tmp_path):
    """A run that dies on frame 11 still writes frames 0..10 as a partial run, then re-raises."""
    out = tmp_path / "out"
    with pytest.raises(FilterError, match="injected failure"):
        pyvslam.run(filter=FailingFilter(fail_on=12), out=out, max_frames=16)
    record = json.loads((out / "run.json").read_text())
    assert record["partial"] is True and record["frames_processed"] == 11
    traj = pio.read_tum(out / "trajectory.tum")
    assert len(traj) == record["frames_posed"] >= 2
    assert not (out / ".lock").exists()
