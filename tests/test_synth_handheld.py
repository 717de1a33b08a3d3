"""Hand-held synthetic presets: imaging effects measured against their models, exact ground truth,
determinism, the distorted camera's file, and the presets' motion statistics."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from pyvslam.cli import main
from pyvslam.datasets import synth
from pyvslam.datasets.synth import handheld, imaging, lens
from pyvslam.datasets.synth.presets import get_preset, pinhole_camera
from pyvslam.datasets.synth.render import Renderer
from pyvslam.datasets.synth.scene import SceneBuilder
from pyvslam.datasets.synth.textures import blocks
from pyvslam.datasets.synth.trajectories import rotation_y
from pyvslam.errors import ConfigError
from tests.test_synth import folder_digest


def wall(texture: np.ndarray, depth_m: float = 3.0, tpm: float = 100.0):
    """A scene of one wall facing the camera at z = ``depth_m``, centred on the optical axis."""
    builder = SceneBuilder()
    h, w = texture.shape
    corner = (-w / tpm / 2, -h / tpm / 2, depth_m)
    builder.rect(corner, (w / tpm, 0, 0), (0, h / tpm, 0), builder.texture(texture), tpm)
    return builder.build()


def yawing(rate_rad_s: float):
    """A camera at the origin turning about world y at a constant rate (motion for ``expose``)."""

    def motion(t: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = [rotation_y(rate_rad_s * ti) for ti in t]
        return T

    return motion


def edge_columns(image: np.ndarray) -> np.ndarray:
    """(H,) sub-pixel column where each row first rises through 127.5 (a dark-to-bright edge)."""
    above = image >= 127.5
    col = np.argmax(above, axis=1)
    rows = np.arange(len(image))
    left, right = image[rows, col - 1], image[rows, col]
    return col - 1 + (127.5 - left) / (right - left)


def test_rolling_shutter_slants_a_vertical_edge_by_the_rows_yaw():
    """Row r is exposed at (r / (H - 1) - 0.5) * readout: the edge at world x = 0 appears at
    u = cx - fx tan(rate * t_r), about 7.9 px of slant top to bottom at 1 rad/s, 30 ms."""
    texture = np.zeros((300, 400), np.float32)
    texture[:, 200:] = 255.0  # a vertical edge at world x = 0
    camera = pinhole_camera(320, 240)
    renderer = Renderer(wall(texture), camera)
    rate, readout = 1.0, 0.03
    motion = yawing(rate)
    rolling = imaging.expose(renderer, motion, 0.0, imaging.Imaging(readout_s=readout))
    t_rows = (np.arange(camera.height) / (camera.height - 1) - 0.5) * readout
    expected = camera.cx - camera.fx * np.tan(rate * t_rows)
    measured = edge_columns(rolling.image)
    assert np.abs(measured - expected).max() < 0.5
    slant = measured[-1] - measured[0]
    assert abs(slant - (expected[-1] - expected[0])) < 0.5 and slant < -7.5
    global_shutter = imaging.expose(renderer, motion, 0.0, imaging.Imaging())
    assert np.ptp(edge_columns(global_shutter.image)) < 0.1


def gradient_energy(image: np.ndarray) -> float:
    """Mean squared horizontal gradient (grey levels^2 per pixel^2)."""
    return float((np.diff(image.astype(np.float64), axis=1) ** 2).mean())


@pytest.mark.parametrize("rate", [0.5, 1.0, 2.0])
def test_motion_blur_matches_the_average_of_renders_over_the_exposure(rate):
    """A yaw at ``rate`` rad/s during 15 ms smears the image by fx * rate * 15 ms (2.0, 3.9,
    7.9 px): the fast blur is the average of 41 renders spread over the exposure, and the
    gradient energy falls as theirs does (measured: to 0.62, 0.36, 0.17 of the sharp image's;
    the fast blur keeps 3-4 % more than that)."""
    texture = blocks(np.random.default_rng(3), (300, 400))
    camera = pinhole_camera(320, 240)
    renderer = Renderer(wall(texture), camera)
    motion = yawing(rate)
    sharp = imaging.expose(renderer, motion, 0.0, imaging.Imaging()).image
    blurred = imaging.expose(renderer, motion, 0.0, imaging.Imaging(exposure_s=0.015)).image
    poses = motion(np.linspace(-0.0075, 0.0075, 41))
    reference = np.mean([renderer.render(T).image for T in poses], axis=0)
    centre = (slice(20, -20), slice(60, -60))  # away from the borders the blur reflects at
    error = np.abs(blurred - reference)[centre]
    assert np.median(error) < 0.1 and np.percentile(error, 90) < 2.0  # measured 0.07, 1.6
    ratio = gradient_energy(blurred[centre]) / gradient_energy(sharp[centre])
    wanted = gradient_energy(reference[centre]) / gradient_energy(sharp[centre])
    assert ratio == pytest.approx(wanted, rel=0.06)
    assert wanted == pytest.approx({0.5: 0.62, 1.0: 0.36, 2.0: 0.17}[rate], abs=0.02)


def test_gain_scales_the_mean_intensity_by_the_auto_exposure_curve(tmp_path):
    """Noise-free frames with and without auto-exposure: over the pixels that clip in neither,
    their ratio is the ratio of the two gain curves, to 0.3 %."""
    frames, fps = 40, 30.0
    on = imaging.Imaging(gain_drift=0.2, read_noise=0.0)
    off = imaging.Imaging(read_noise=0.0)
    args = {"preset": "loop_room", "frames": frames, "width": 80, "height": 60, "seed": 1}
    seq_on = synth.render(tmp_path / "on", imaging=on, **args)
    seq_off = synth.render(tmp_path / "off", imaging=off, **args)
    ratios, wanted = [], []
    for i, name in enumerate(sorted(p.name for p in (seq_on / "rgb").iterdir())):
        a = cv2.imread(str(seq_on / "rgb" / name), 0).astype(np.float64)
        b = cv2.imread(str(seq_off / "rgb" / name), 0).astype(np.float64)
        fine = (a < 255) & (b < 255) & (b > 20)
        ratios.append(a[fine].sum() / b[fine].sum())
        wanted.append(imaging.gain_at(on, 1, i / fps, i) / imaging.gain_at(off, 1, i / fps, i))
    np.testing.assert_allclose(ratios, wanted, rtol=3e-3)
    curve = [imaging.gain_at(on, 1, t, 0) for t in np.arange(0, 49, 0.1)]
    assert 0.8 <= min(curve) < 0.88 and 1.12 < max(curve) <= 1.2  # +-20 % over seconds


def test_noise_has_the_read_and_shot_variance():
    signal = np.concatenate([np.full((200, 200), 40.0), np.full((200, 200), 160.0)])
    noisy = imaging.sensor(signal, imaging.HANDHELD, np.random.default_rng(0)).astype(float)
    for rows, level in ((slice(0, 200), 40.0), (slice(200, 400), 160.0)):
        variance = noisy[rows].var()
        wanted = 2.0**2 + 0.1 * level + 1 / 12  # read, shot, quantization
        assert variance == pytest.approx(wanted, rel=0.05)


def test_distorted_render_puts_known_points_where_the_lens_model_does():
    """White squares on a dark wall 2 m away: their centroids in the fr1-distorted render sit at
    cv2.projectPoints' pixels, and pyvslam's undistort_points takes them back to the pinhole
    projection (both within 0.5 px, corners of the image included; measured: 0.14 and 0.12 px,
    where the lens moves the corner points by up to 13.7 px)."""
    tpm = 200.0
    texture = np.full((600, 800), 20.0, np.float32)  # 4 m x 3 m
    xs, ys = np.linspace(-1.12, 1.12, 7), np.linspace(-0.85, 0.75, 5)  # out to the corners
    texel = np.array([(round((x + 2.0) * tpm), round((y + 1.5) * tpm)) for y in ys for x in xs])
    for c, r in texel:
        texture[r - 5 : r + 5, c - 5 : c + 5] = 240.0  # 5 cm; texel centres at (i + 0.5) / tpm
    points = np.column_stack([texel / tpm - (2.0, 1.5), np.full(len(texel), 2.0)])
    camera = lens.fr1_camera()
    view = Renderer(wall(texture, 2.0, tpm), camera).render(np.eye(4))
    bright = np.clip(view.image - 20.0, 0, None)
    count, labels = cv2.connectedComponents((bright > 60).astype(np.uint8))
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    found = np.array(
        [
            [(u * bright)[labels == k].sum(), (v * bright)[labels == k].sum()]
            / bright[labels == k].sum()
            for k in range(1, count)
        ]
    )
    predicted = cv2.projectPoints(points, np.zeros(3), np.zeros(3), camera.K, camera.distortion)[
        0
    ].reshape(-1, 2)
    inside = (predicted[:, 0] > 8) & (predicted[:, 0] < 631) & (predicted[:, 1] > 8)
    inside &= predicted[:, 1] < 471
    assert inside.all() and count - 1 == len(points)
    nearest = np.linalg.norm(found[:, None] - predicted[None, inside], axis=2)
    assert nearest.min(axis=1).max() < 0.5
    ideal = camera.project(points[inside])
    back = camera.undistort_points(found[nearest.argmin(axis=0)])
    assert np.abs(back - ideal).max() < 0.5


def test_handheld_render_is_byte_identical_per_seed_and_its_truth_is_exact(tmp_path):
    tum = pytest.importorskip("pyvslam.datasets.tum")
    args = {"preset": "rotation_handheld", "frames": 3, "width": 96, "height": 72}
    a = synth.render(tmp_path / "a", seed=3, **args)
    assert folder_digest(a) == folder_digest(synth.render(tmp_path / "b", seed=3, **args))
    assert folder_digest(a) != folder_digest(synth.render(tmp_path / "c", seed=4, **args))
    sequence = tum.TumSequence(a)
    spec = get_preset("rotation_handheld")
    np.testing.assert_allclose(
        sequence.ground_truth.T_world_cam, spec.motion(np.arange(3) / 30.0), atol=1e-6, rtol=0
    )
    written, wanted = sequence.camera, synth.camera_for(96, 72, "rotation_handheld")
    assert written.dist == wanted.dist == lens.fr1_camera(96, 72).dist
    np.testing.assert_allclose(written.K, wanted.K, atol=1e-6, rtol=0)
    assert written.is_distorted
    info = json.loads((a / "synth.json").read_text())
    assert info["imaging"] == {
        "exposure_s": 0.015,
        "readout_s": 0.03,
        "gain_drift": 0.2,
        "read_noise": 2.0,
        "shot_noise": 0.1,
        "distortion": 1.0,
    }


@pytest.mark.parametrize(
    "preset, frames, speed, rotation",
    [
        ("room_handheld", 1470, 0.33, 30.0),  # TUM fr1_room: 0.334 m/s, 29.9 deg/s
        ("rotation_handheld", 300, 0.09, 50.0),  # the fr1_rpy clip: 0.089 m/s, 52.6 deg/s
        ("loop_room", 960, 0.45, 32.5),
        ("loop_drive", 320, 5.0, 11.8),
    ],
)
def test_preset_paths_have_their_target_statistics(preset, frames, speed, rotation):
    truth = synth.trajectory_for(preset)
    fps = get_preset(preset).fps
    assert len(truth) == frames
    assert truth.timestamps[-1] - truth.timestamps[0] == pytest.approx((frames - 1) / fps)
    mean_speed, mean_rotation = handheld.motion_stats(truth.T_world_cam, fps)
    assert mean_speed == pytest.approx(speed, rel=0.05)
    assert mean_rotation == pytest.approx(rotation, rel=0.05)
    assert len(synth.trajectory_for(preset, 50)) == 50


def heading_deg(T: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Angle (deg) between the viewing directions of poses T (N, 4, 4) and S (M, 4, 4): (N, M)."""
    cos = np.clip(T[:, :3, 2] @ S[:, :3, 2].T, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


@pytest.mark.parametrize(
    "preset, overlap_s, reach_m, turn_deg",
    [("loop_room", 16.0, 0.12, 15.0), ("loop_drive", 3.2, 0.05, 2.0)],
)
def test_loop_presets_come_back_over_their_start(preset, overlap_s, reach_m, turn_deg):
    """Every pose of the loop's last ``overlap_s`` seconds has one of the path's first stretch
    within ``reach_m`` looking the same way (within ``turn_deg``; measured: loop_room 8.8 cm and
    10.7 deg, the hand wobbling differently; loop_drive 1.9 cm, 0.8 deg); loop_room also ends
    where it started."""
    T = synth.trajectory_for(preset).T_world_cam
    fps = get_preset(preset).fps
    tail, head = T[-int(overlap_s * fps) :], T[: int(overlap_s * fps) + 20]
    distance = np.linalg.norm(tail[:, None, :3, 3] - head[None, :, :3, 3], axis=2)
    assert ((distance < reach_m) & (heading_deg(tail, head) < turn_deg)).any(axis=1).all()
    if preset == "loop_room":
        assert np.linalg.norm(T[-1, :3, 3] - T[0, :3, 3]) < 0.05


def test_effects_are_named_and_checked(tmp_path, capsys):
    assert synth.with_effects(["blur"]) == synth.Imaging(exposure_s=0.015)
    assert (
        synth.parse_effects("none") == synth.PLAIN and synth.parse_effects("all") == synth.HANDHELD
    )
    with pytest.raises(ConfigError, match="unknown imaging effect 'fog'.*rolling_shutter"):
        synth.parse_effects("blur,fog")
    with pytest.raises(ConfigError, match="readout_s must be a finite number >= 0"):
        synth.Imaging(readout_s=-0.01)
    with pytest.raises(ConfigError, match="no continuous path.*room_handheld"):
        synth.render(tmp_path / "x", preset="sweep", frames=2, imaging=synth.with_effects(["blur"]))
    out = tmp_path / "cli"
    argv = ["synth", "--out", str(out), "--preset", "loop_room", "--frames", "2"]
    argv += [
        "--width",
        "48",
        "--height",
        "36",
        "--effects",
        "rolling_shutter,noise",
        "--no-progress",
    ]
    assert main(argv) == 0
    info = json.loads((out / "synth.json").read_text())["imaging"]
    assert info == {
        **dataclasses.asdict(synth.PLAIN),
        "readout_s": 0.03,
        "read_noise": 2.0,
        "shot_noise": 0.1,
    }
    assert "Camera.k1: 0.0\n" in (out / "camera.yaml").read_text()
