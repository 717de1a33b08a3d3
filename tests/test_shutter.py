"""The rolling shutter undone: keypoints turned back to the centre row's view, the turn between two
frames found near a guess, and the readout time carried by the camera and its file."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import pyvslam
from pyvslam.camera import Camera
from pyvslam.config import override, resolve
from pyvslam.datasets import synth
from pyvslam.datasets.camera_file import read_camera_file
from pyvslam.datasets.synth import imaging
from pyvslam.datasets.synth.presets import pinhole_camera
from pyvslam.datasets.synth.render import Renderer
from pyvslam.datasets.synth.trajectories import rotation_y
from pyvslam.errors import CameraError
from pyvslam.frontend.rotation import rotation_between, turn_near
from pyvslam.frontend.shutter import row_offsets, unroll
from tests.test_synth_handheld import edge_columns, wall, yawing


def turn_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0])))


def test_unroll_puts_a_rendered_slanted_edge_back_where_the_centre_row_saw_it():
    """A yaw of 1 rad/s and a 30 ms readout slant a vertical edge by 7.9 px top to bottom;
    unrolled with the camera's turn over one 30 Hz frame, every row's edge point is back on the
    global-shutter column within the edge's own sub-pixel error."""
    texture = np.zeros((300, 400), np.float32)
    texture[:, 200:] = 255.0
    camera = pinhole_camera(320, 240)
    renderer = Renderer(wall(texture), camera)
    rate, readout, dt = 1.0, 0.03, 1 / 30
    rolling = imaging.expose(renderer, yawing(rate), 0.0, imaging.Imaging(readout_s=readout))
    sharp = imaging.expose(renderer, yawing(rate), 0.0, imaging.Imaging())
    rows = np.arange(camera.height, dtype=np.float64)
    seen = np.c_[edge_columns(rolling.image), rows]
    truth = np.median(edge_columns(sharp.image))
    # camera coordinates of frame t + dt from those of frame t: the world turned back by the yaw
    R_cur_prev = rotation_y(rate * dt).T
    back = unroll(seen, rows, camera.K, R_cur_prev, dt, readout, camera.height)
    assert np.ptp(seen[:, 0]) > 7.5  # the slant is there
    assert np.abs(back[:, 0] - truth).max() < 0.3
    # only the turn over each row's own time is undone: the centre row stays (to 0.05 px), and
    # rows move along the edge by less than a pixel (the yaw tilts them a little)
    centre = camera.height // 2
    assert abs(back[centre, 0] - seen[centre, 0]) < 0.05
    assert np.abs(back[:, 1] - rows).max() < 1.0
    # the opposite turn doubles the slant instead
    wrong = unroll(seen, rows, camera.K, R_cur_prev.T, dt, readout, camera.height)
    assert np.ptp(wrong[:, 0]) > 2 * 7.5


def test_unroll_leaves_the_pixels_alone_without_readout_or_turn():
    K = pinhole_camera(320, 240).K
    uv = np.array([[10.0, 5.0], [300.0, 230.0]])
    R = rotation_y(0.02)
    assert np.array_equal(unroll(uv, uv[:, 1], K, R, 1 / 30, 0.0, 240), uv)
    assert np.array_equal(unroll(uv, uv[:, 1], K, np.eye(3), 1 / 30, 0.03, 240), uv)
    np.testing.assert_allclose(row_offsets([0, 119.5, 239], 240, 0.03), [-0.015, 0.0, 0.015])


def rays_seen(points: np.ndarray, R_cam_world: np.ndarray, K: np.ndarray) -> np.ndarray:
    cam = points @ R_cam_world.T
    pix = cam @ K.T
    return pix[:, :2] / pix[:, 2:3]


@pytest.mark.parametrize("guess_off_deg", [0.0, 1.5])
def test_turn_near_finds_the_turn_from_a_guess_as_the_brute_force_search_does(guess_off_deg):
    """400 points seen from one centre before and after a 2.5 degree turn, each with its own
    random descriptor: the radius search around a guess 0 or 1.5 degrees off finds the turn to
    within 0.01 degree, as the all-pairs search does."""
    rng = np.random.default_rng(0)
    K = pinhole_camera(640, 480).K
    points = np.c_[rng.uniform(-2, 2, (400, 2)), rng.uniform(2, 6, 400)]
    R_a = np.eye(3)
    R_b = cv2.Rodrigues(np.radians([0.8, 2.2, 0.9]))[0]
    uv_a, uv_b = rays_seen(points, R_a, K), rays_seen(points, R_b, K)
    uv_b += rng.normal(0, 0.3, uv_b.shape)
    desc = rng.integers(0, 256, (400, 32), dtype=np.uint8)
    order = rng.permutation(400)  # frame b lists its keypoints in another order
    truth = R_b @ R_a.T
    guess = cv2.Rodrigues(cv2.Rodrigues(truth)[0] * (1 - guess_off_deg / turn_deg(truth)))[0]
    near, n_near = turn_near(uv_a, desc, uv_b[order], desc[order], K, guess, 30.0, 4.0)
    brute, n_brute = rotation_between(uv_a, desc, uv_b[order], desc[order], K, 4.0)
    assert turn_deg(near.T @ truth) < 0.01 and turn_deg(brute.T @ truth) < 0.01
    assert n_near == n_brute == 400


def test_turn_near_says_nothing_when_the_guess_is_far_off():
    rng = np.random.default_rng(1)
    K = pinhole_camera(640, 480).K
    points = np.c_[rng.uniform(-2, 2, (300, 2)), rng.uniform(2, 6, 300)]
    R_b = cv2.Rodrigues(np.radians([0.0, 10.0, 0.0]))[0]
    uv_a, uv_b = rays_seen(points, np.eye(3), K), rays_seen(points, R_b, K)
    desc = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    R, n = turn_near(uv_a, desc, uv_b, desc, K, np.eye(3), 30.0, 4.0)  # 90 px away
    assert R is None and n == 0


def test_the_camera_and_its_file_carry_the_readout_time(tmp_path):
    camera = synth.camera_for(96, 72, "rotation_handheld")
    assert camera.readout_s == imaging.HANDHELD.readout_s == 0.03
    folder = synth.render(tmp_path / "r", preset="rotation_handheld", frames=2, width=96, height=72)
    assert read_camera_file(folder / "camera.yaml").readout_s == 0.03
    plain = synth.render(
        tmp_path / "p",
        preset="rotation_handheld",
        frames=2,
        width=96,
        height=72,
        imaging=imaging.parse_effects("blur"),
    )
    assert "readout" not in (plain / "camera.yaml").read_text()
    assert read_camera_file(plain / "camera.yaml").readout_s == 0.0
    assert camera.scaled(0.5).readout_s == 0.03


@pytest.mark.parametrize("value", [-0.01, 1.0, float("nan")])
def test_an_impossible_readout_time_is_refused(tmp_path, value):
    with pytest.raises(CameraError, match="readout_s"):
        Camera(640, 480, 500.0, 500.0, 320.0, 240.0, readout_s=value)
    text = (
        "%YAML:1.0\nCamera.fx: 500\nCamera.fy: 500\nCamera.cx: 320\nCamera.cy: 240\n"
        "Camera.k1: 0\nCamera.k2: 0\nCamera.p1: 0\nCamera.p2: 0\nCamera.width: 640\n"
        f"Camera.height: 480\nCamera.readout_s: {value}\n"
    )
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    with pytest.raises(CameraError, match=str(path)):
        read_camera_file(path)


@pytest.fixture(scope="module")
def rolling_turn(tmp_path_factory):
    """The first 90 frames of ``rotation_handheld`` (50 degrees/s) with a 30 ms rolling shutter
    and no other effect, and the odometry's ATE (m) with the shutter undone and not."""
    folder = synth.render(
        tmp_path_factory.mktemp("rs") / "rot",
        preset="rotation_handheld",
        frames=90,
        imaging=imaging.parse_effects("rolling_shutter"),
    )
    out = {}
    for readout in (-1.0, 0.0):  # the camera's 30 ms, and none
        config = override(resolve("handheld"), {"tracking.readout_s": readout})
        result = pyvslam.run(
            images=None,
            seq=str(folder),
            config=config,
            seed=0,
            progress=False,
            out=tmp_path_factory.mktemp("run"),
            overwrite=True,
        )
        out[readout] = (result.n_posed, result.ate.rmse)
    return out


@pytest.mark.slow
def test_undoing_the_rolling_shutter_more_than_halves_the_error_of_a_turning_camera(rolling_turn):
    """Measured (seed 0): 86/90 posed either way, ATE 6.7 mm undone against 24.2 mm not."""
    (posed_on, ate_on), (posed_off, ate_off) = rolling_turn[-1.0], rolling_turn[0.0]
    assert posed_on >= 85 and posed_off >= 85
    assert ate_on < 0.010
    assert ate_on < 0.5 * ate_off
