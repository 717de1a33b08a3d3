"""Two-view initialization on synthetic views: model selection, pose recovery, rejection."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.config import InitConfig, override, resolve
from pyvslam.frontend.initializer import (
    TwoViewRejection,
    TwoViewResult,
    initialize_two_view,
    rotation_free_parallax,
)
from pyvslam.initialization import MapInitializer, NewMap
from pyvslam.types import Frame, Keypoints

K = np.array([[700.0, 0, 600], [0, 700.0, 185], [0, 0, 1]])


def _rot_y(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _views(points: np.ndarray, R: np.ndarray, t: np.ndarray, noise: float, seed: int = 0):
    """Pixels of world points in camera 1 (identity) and camera 2 (x2 = R x1 + t)."""
    rng = np.random.default_rng(seed)
    p2 = points @ R.T + t
    uv1 = (points @ K.T)[:, :2] / points[:, 2:3]
    uv2 = (p2 @ K.T)[:, :2] / p2[:, 2:3]
    uv1 += rng.normal(0, noise, uv1.shape)
    uv2 += rng.normal(0, noise, uv2.shape)
    return uv1, uv2


def _general_scene(n: int = 400, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-6, 6, n), rng.uniform(-2, 2, n), rng.uniform(5, 20, n)]


def _planar_scene(n: int = 400, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-4, 4, n), rng.uniform(-2, 2, n)
    return np.c_[x, y, 8.0 + 0.3 * x]  # a slanted wall


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


@pytest.mark.parametrize("general_model", ["essential", "fundamental"])
def test_general_scene_picks_the_epipolar_model_and_recovers_motion(general_model):
    R, t = _rot_y(3.0), np.array([0.3, 0.0, -1.0])
    uv1, uv2 = _views(_general_scene(), R, t, noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(general_model=general_model), seed=0)
    assert isinstance(res, TwoViewResult), res
    assert res.model == "F"
    assert _angle_deg(res.T_cam2_cam1[:3, :3], R) < 0.3
    t_est = res.T_cam2_cam1[:3, 3]
    assert np.degrees(np.arccos(t_est @ t / np.linalg.norm(t))) < 3.0
    assert len(res.points_cam1) >= 300


def test_planar_scene_picks_homography_and_recovers_motion():
    R, t = _rot_y(4.0), np.array([1.0, 0.1, -0.5])
    uv1, uv2 = _views(_planar_scene(), R, t, noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(), seed=0)
    assert isinstance(res, TwoViewResult), res
    assert res.model == "H"
    assert _angle_deg(res.T_cam2_cam1[:3, :3], R) < 0.5
    t_est = res.T_cam2_cam1[:3, 3]
    assert np.degrees(np.arccos(t_est @ t / np.linalg.norm(t))) < 5.0


@pytest.mark.parametrize("baseline", [0.0, 0.01])
def test_too_little_parallax_is_rejected(baseline):
    R, t = _rot_y(1.0), np.array([baseline, 0.0, 0.0])
    uv1, uv2 = _views(_general_scene(), R, t, noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(), seed=0)
    assert isinstance(res, TwoViewRejection)


def test_too_few_matches_is_rejected_with_a_reason():
    uv1, uv2 = _views(_general_scene(50), _rot_y(2.0), np.array([0.5, 0, -1.0]), noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(min_matches=100), seed=0)
    assert isinstance(res, TwoViewRejection)
    assert "50 matches" in res.reason


def test_same_seed_same_result():
    uv1, uv2 = _views(_general_scene(), _rot_y(3.0), np.array([0.3, 0.0, -1.0]), noise=1.0)
    a = initialize_two_view(uv1, uv2, K, InitConfig(), seed=3)
    b = initialize_two_view(uv1, uv2, K, InitConfig(), seed=3)
    assert np.array_equal(a.T_cam2_cam1, b.T_cam2_cam1)
    assert np.array_equal(a.points_cam1, b.points_cam1)


def _true_parallax(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> float:
    """The 50th-largest angle between the rays from the two camera centres to the points."""
    c2 = -R.T @ t
    r1 = points / np.linalg.norm(points, axis=1, keepdims=True)
    r2 = (points - c2) / np.linalg.norm(points - c2, axis=1, keepdims=True)
    return float(np.sort(np.degrees(np.arccos(np.clip(np.sum(r1 * r2, 1), -1, 1))))[::-1][50])


def test_rotation_free_parallax_sees_translation_and_not_rotation():
    X = _general_scene()
    turned = _views(X, _rot_y(5.0), np.zeros(3), noise=0.5)
    assert rotation_free_parallax(*turned, K) < 0.2  # what is left is the 0.5 px noise
    R, t = _rot_y(2.0), np.array([0.0, 0.0, -1.0])  # forward: nothing of it looks like a turn
    true = _true_parallax(X, R, t)
    assert true > 3.0
    assert rotation_free_parallax(*_views(X, R, t, noise=0.5), K) == pytest.approx(true, abs=0.1)
    # Sideways in a narrow view is mostly explained by a turn (bas-relief): less of it is left.
    R, t = _rot_y(2.0), np.array([0.5, 0.0, 0.0])
    free = rotation_free_parallax(*_views(X, R, t, noise=0.5), K)
    assert 0.5 < free < 0.5 * _true_parallax(X, R, t)


def test_a_turn_with_a_small_step_waits_for_parallax_no_rotation_explains():
    """Triangulated points may show parallax a wrong translation gives them; this check may not."""
    R, t = _rot_y(4.0), np.array([0.04, 0.0, -0.04])
    uv1, uv2 = _views(_general_scene(), R, t, noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(), seed=0)
    assert isinstance(res, TwoViewRejection)
    assert "rotation" in res.reason and res.parallax_deg < 1.0


@pytest.fixture(scope="module")
def carpet_start(tmp_path_factory):
    """The first 16 frames of ``synth --preset sweep_foliage --seed 4`` (carpet, tiles, ivy)."""
    from pyvslam.datasets.synth import render
    from pyvslam.datasets.tum import TumSequence

    folder = tmp_path_factory.mktemp("carpet") / "sweep_foliage_4"
    return TumSequence(render(folder, preset="sweep_foliage", frames=16, seed=4))


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_on_repeated_texture_the_best_of_three_essential_matrices_keeps_the_step(
    carpet_start, seed
):
    """A third of the matches of frames 0 and 8 are wrong here (571 matches, about 350 fit).

    One USAC run with seed 1's sample order settled on a turn that explains the sideways step
    (translation 41.7 degrees off, parallax 1.7 instead of 6.5 degrees, a lower score); that run
    went on to lose 21 % of the path (RESULTS.md). With three tries the best score wins, and
    the first map's step points the true way.
    """
    from pyvslam.odometry import VisualOdometry

    seq = carpet_start
    vo = VisualOdometry(seq.camera, seed=seed)
    for frame in seq:
        vo.process(frame)
        if vo.map is not None:
            break
    assert vo.map is not None, "not initialized within 16 frames"
    kf1, kf2 = vo.map.keyframes[0], vo.map.keyframes[1]
    T21 = kf2.T_cam_world @ kf1.T_world_cam
    gt = seq.ground_truth.T_world_cam
    T21_gt = np.linalg.inv(gt[kf2.frame_index]) @ gt[kf1.frame_index]
    t, t_gt = T21[:3, 3], T21_gt[:3, 3]
    angle = np.degrees(np.arccos(t @ t_gt / np.linalg.norm(t) / np.linalg.norm(t_gt)))
    assert angle < 10.0
    assert _angle_deg(T21[:3, :3], T21_gt[:3, :3]) < 1.5


def test_most_inliers_must_triangulate_in_front_of_both_views():
    """ORB-SLAM's nMinGood: matches that fit the epipolar geometry but lie behind a camera."""
    R, t = _rot_y(3.0), np.array([0.3, 0.0, -1.0])  # camera 2 is 1 unit ahead of camera 1
    rng = np.random.default_rng(5)
    n = 150
    behind = np.c_[rng.uniform(-0.2, 0.2, n), rng.uniform(-0.1, 0.1, n), rng.uniform(0.3, 0.8, n)]
    uv1, uv2 = _views(np.r_[_general_scene(), behind], R, t, noise=0.5)
    res = initialize_two_view(uv1, uv2, K, InitConfig(min_good_share=0.9), seed=0)
    assert isinstance(res, TwoViewRejection)
    assert "inliers triangulate < 90%" in res.reason
    accepted = initialize_two_view(uv1, uv2, K, InitConfig(min_good_share=0.0), seed=0)
    assert isinstance(accepted, TwoViewResult), accepted
    assert _angle_deg(accepted.T_cam2_cam1[:3, :3], R) < 0.5


def _sliding_frames(n_frames: int, step_m: float, n_points: int = 600):
    """(Frame, Keypoints, uv) of a camera sliding sideways ``step_m`` a frame before a general
    scene, every point seen in every frame with the same descriptor (so all of them match)."""
    rng = np.random.default_rng(4)
    X = np.c_[
        rng.uniform(-2, 2, n_points), rng.uniform(-1, 1, n_points), rng.uniform(1.5, 6, n_points)
    ]
    desc = rng.integers(0, 256, (n_points, 32), dtype=np.uint8)
    image = np.zeros((370, 1200), np.uint8)
    out = []
    for i in range(n_frames):
        _, uv = _views(X, np.eye(3), np.array([-step_m * i, 0.0, -0.5 * step_m * i]), 0.3, i)
        kps = Keypoints(
            uv.astype(np.float32),
            np.full(n_points, 31.0, np.float32),
            np.zeros(n_points, np.int32),
            np.zeros(n_points, np.float32),
            np.ones(n_points, np.float32),
            desc,
        )
        out.append((Frame(i, 0.1 * i, image), kps, uv))
    return out


def _first_map_frame(starter: MapInitializer, frames) -> int | None:
    """Frames go to the initializer until one starts a map; that frame's index, else None."""
    for frame, kps, uv in frames:
        if isinstance(starter.add(frame, kps, uv, first_keyframe_id=0), NewMap):
            return frame.index
    return None


def test_the_first_map_waits_for_a_wider_baseline_while_its_view_holds():
    """600 points in view all along: a pair 5 frames apart (5.6 cm at 1.5-6 m) would do, but the
    first map waits for 15 frames apart; a map after it (a new map after a loss) does not."""
    frames = _sliding_frames(20, step_m=0.01)
    hurried = resolve("handheld")
    assert hurried.init.patient_frames_apart == 0  # off unless asked for
    assert _first_map_frame(MapInitializer(K, hurried, seed=0), frames) == 5
    patient = override(hurried, {"init.patient_frames_apart": 15})
    starter = MapInitializer(K, patient, seed=0)
    assert _first_map_frame(starter, frames) == 15
    assert _first_map_frame(starter, frames) == 5  # the second map: no waiting
    few = override(patient, {"init.patient_matches": 601})
    assert _first_map_frame(MapInitializer(K, few, seed=0), frames) == 5  # its view is going
