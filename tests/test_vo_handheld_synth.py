"""The hand-held preset on a turning camera's render: the first map's baseline.

rotation_handheld (render seed 2, all hand-held effects) turns at 50 degrees/s while the hand
drifts a few centimetres. Started on frames 0 and 5 (1.5 cm apart), the first map's depths are
so noisy that the tracking reads nearly every sideways step as a turn; waiting while the first
view holds (``--set init.patient_frames_apart=15`` on the preset) keeps half of them.
Measured on the first 150 frames (run seed 0): x and y slopes 0.52 and 0.59 with the wait,
0.05 and 0.07 with the preset alone; ATE 18 mm against 27 mm.
"""

from __future__ import annotations

import pytest

import pyvslam
from pyvslam.config import override, resolve
from pyvslam.datasets import open_sequence
from pyvslam.evaluation.axes import translation_axes

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def turning_runs(tmp_path_factory):
    """{patient_frames_apart: (run result, axis recovery)} for 15 and the preset's 0."""
    from pyvslam.datasets.synth import render

    folder = render(tmp_path_factory.mktemp("rot") / "r", "rotation_handheld", frames=150, seed=2)
    gt = open_sequence(str(folder)).ground_truth
    out = {}
    for wait in (15, 0):
        config = override(resolve("handheld"), {"init.patient_frames_apart": wait})
        result = pyvslam.run(str(folder), config=config, seed=0, write=False)
        out[wait] = (result, translation_axes(result.trajectory, gt))
    return out


def test_the_first_map_waits_for_frame_15_and_keeps_the_sideways_steps(turning_runs):
    result, axes = turning_runs[15]
    assert result.n_posed >= 134  # 136 of 150: frames 0-14 wait for the first map
    assert axes.slope[0] > 0.35 and axes.slope[1] > 0.39
    assert 0.9 < axes.slope[2] < 1.1
    assert result.ate.rmse < 0.027


def test_a_first_map_from_frames_5_apart_reads_the_sideways_steps_as_turns(turning_runs):
    result, axes = turning_runs[0]
    assert result.n_posed >= 144
    assert axes.slope[0] < 0.1 and axes.slope[1] < 0.1
    assert axes.slope[2] > 0.8
