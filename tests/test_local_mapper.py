"""Local mapping inside a run: every_keyframes > 1 with a deferred window, and the pose the next
frame is predicted from; the camera's distorted-pixel path. Runs on the demo clip."""

from __future__ import annotations

import cv2
import numpy as np

from pyvslam.camera import Camera
from pyvslam.config import VOConfig, override
from pyvslam.datasets import open_sequence
from pyvslam.evaluation import evaluate
from pyvslam.odometry import VisualOdometry

FR1 = Camera(640, 480, 517.306408, 516.469215, 318.643040, 255.313989,
             (0.262383, -0.953104, -0.005358, 0.002628, 1.163314))  # fmt: skip


def test_every_second_keyframe_with_a_deferred_window_keeps_the_next_prediction_corrected():
    seq = open_sequence(None)  # the demo clip
    cfg = override(VOConfig(), {"backend.every_keyframes": 2, "backend.deferred_s": 10.0})
    vo = VisualOdometry(seq.camera, cfg, seed=0)
    checked = 0
    for i in range(60):
        r = vo.process(seq.frame(i))
        if r.is_keyframe and vo.map is not None and len(vo.map.keyframes) > 2:
            # the window written at this keyframe moved it: tracking goes on from where it is
            # now, not from the pose it was tracked at
            assert np.array_equal(vo.motion.T_cw_last, vo.map.keyframes[-1].T_cam_world), r.index
            checked += 1
    vo.finish()
    n_kf = len(vo.map.keyframes)
    assert checked >= 8
    assert vo.mapper.windows == 1 + (n_kf - 2 + 1) // 2  # the first map's, then every second
    ate = evaluate(vo.trajectory(), seq.ground_truth, align="sim3").rmse
    assert ate < 0.35  # measured 0.230 m over 56 posed frames (17 keyframes, 9 windows)


def test_a_run_is_repeatable_bit_for_bit_with_the_covisibility_window():
    seq = open_sequence(None)

    def poses(seed):
        vo = VisualOdometry(seq.camera, seed=seed)
        for i in range(40):
            vo.process(seq.frame(i))
        vo.finish()
        return vo.trajectory().T_world_cam

    assert np.array_equal(poses(2), poses(2))


def test_distorted_pixels_undistort_to_the_pinhole_projection():
    rng = np.random.default_rng(0)
    X = rng.uniform([-1.0, -0.8, 1.5], [1.0, 0.8, 3.0], (200, 3))
    ideal = FR1.project(X)
    distorted, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), FR1.K, FR1.distortion)
    distorted = distorted.reshape(-1, 2)
    assert np.abs(distorted - ideal).max() > 5.0  # fr1's lens moves the corners by pixels
    back = FR1.undistort_points(distorted)
    inside = (ideal[:, 0] > 20) & (ideal[:, 0] < 620) & (ideal[:, 1] > 20) & (ideal[:, 1] < 460)
    assert inside.sum() > 100
    assert np.abs(back[inside] - ideal[inside]).max() < 0.05
