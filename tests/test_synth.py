"""Synthetic sequences: layout, ground-truth round trip, determinism, geometry, dense regions."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from pyvslam.cli import main
from pyvslam.datasets import synth
from pyvslam.datasets.synth.render import Renderer
from pyvslam.datasets.synth.scene import SceneBuilder
from pyvslam.datasets.synth.textures import blocks
from pyvslam.errors import ConfigError, OutputError

_SCENES: dict[str, object] = {}


def scene(preset: str):
    """Scenes are built once per test session (a few seconds for the street)."""
    if preset not in _SCENES:
        _SCENES[preset] = synth.scene_for(preset, seed=0)
    return _SCENES[preset]


def as_u8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def folder_digest(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(path.relative_to(folder).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def test_unknown_preset_is_a_config_error_naming_the_allowed_ones(tmp_path):
    with pytest.raises(ConfigError) as info:
        synth.render(tmp_path / "x", preset="forest")
    for name in synth.PRESETS:
        assert name in str(info.value)
    assert not (tmp_path / "x").exists()


def test_refuses_a_non_empty_folder_that_is_not_a_synth_output(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(OutputError, match="not empty"):
        synth.render(tmp_path, preset="sweep", frames=2, width=32, height=24)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_rerender_replaces_an_earlier_output_and_leaves_no_temporary_folder(tmp_path):
    out = tmp_path / "seq"
    synth.render(out, preset="sweep", frames=4, width=32, height=24)
    synth.render(out, preset="sweep", frames=2, width=32, height=24)
    assert len(list((out / "rgb").glob("*.png"))) == 2
    assert len((out / "rgb.txt").read_text().splitlines()) == 2 + 2  # two comment lines
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]


@pytest.mark.parametrize("preset", list(synth.PRESETS))
def test_ground_truth_round_trips_through_the_tum_loader(tmp_path, preset):
    tum = pytest.importorskip("pyvslam.datasets.tum")
    out = synth.render(tmp_path / preset, preset=preset, frames=20, width=160, height=120)
    sequence = tum.TumSequence(out)
    truth = synth.trajectory_for(preset, 20)
    assert len(sequence) == 20
    np.testing.assert_allclose(sequence.timestamps, truth.timestamps, atol=1e-6, rtol=0)
    assert sequence.ground_truth is not None and len(sequence.ground_truth) == 20
    np.testing.assert_allclose(
        sequence.ground_truth.timestamps, truth.timestamps, atol=1e-6, rtol=0
    )
    np.testing.assert_allclose(
        sequence.ground_truth.T_world_cam, truth.T_world_cam, atol=1e-6, rtol=0
    )
    camera = synth.camera_for(160, 120, preset)
    np.testing.assert_allclose(sequence.camera.K, camera.K, atol=1e-6, rtol=0)  # 6 decimals
    assert sequence.camera.dist == camera.dist
    assert camera.is_distorted == (preset.endswith("_handheld") or preset == "loop_room")
    assert sequence.frame(19).image.shape == (120, 160)
    dense_share = np.mean(
        [cv2.imread(str(p), 0).mean() / 255 for p in sorted((out / "mask").glob("*.png"))]
    )
    if preset.endswith("_foliage"):
        assert dense_share > 0.15
    else:
        assert dense_share == 0.0


def test_same_seed_gives_byte_identical_files_and_another_seed_does_not(tmp_path):
    args = {"preset": "sweep_foliage", "frames": 3, "width": 96, "height": 72}
    a = folder_digest(synth.render(tmp_path / "a", seed=3, **args))
    b = folder_digest(synth.render(tmp_path / "b", seed=3, **args))
    c = folder_digest(synth.render(tmp_path / "c", seed=4, **args))
    assert a == b
    assert a != c


def test_a_rendered_plane_matches_its_texture_warped_by_the_exact_homography():
    """Pixel (u, v) must show the texel that the pose and K project there, to grey-level accuracy."""
    rng = np.random.default_rng(5)
    texture = blocks(rng, (300, 400))
    builder = SceneBuilder()
    tpm = 100.0  # 400 x 300 texels = a 4 m x 3 m wall
    builder.rect((-2.0, -1.5, 3.0), (4.0, 0, 0), (0, 3.0, 0), builder.texture(texture), tpm)
    camera = synth.camera_for(320, 240)  # fx = 262.5: one pixel spans >= 1.1 texels at 3 m+
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.05, -0.2, 0.03]))[0]
    T[:3, 3] = (0.3, -0.1, -0.6)
    view = Renderer(builder.build(), camera).render(T)
    # texel (x, y) -> world corner + (x + 0.5, y + 0.5) / tpm along u, v -> camera -> pixel
    R, t = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3]
    to_world = np.array(
        [[1 / tpm, 0, -2.0 + 0.5 / tpm], [0, 1 / tpm, -1.5 + 0.5 / tpm], [0, 0, 3.0]]
    )
    H = camera.K @ (R @ to_world + np.outer(t, [0, 0, 1]))
    expected = cv2.warpPerspective(
        texture, H, (camera.width, camera.height), flags=cv2.INTER_LINEAR
    )
    inner = cv2.erode((view.plane == 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert inner.mean() > 0.5
    error = np.abs(view.image - expected)[inner]
    assert np.median(error) < 2.0
    assert np.percentile(error, 90) < 12.0
    # the same comparison one pixel off is much worse: the test can tell a misplaced texture
    shifted = np.abs(view.image[:, 1:] - expected[:, :-1])[inner[:, 1:]]
    assert np.median(shifted) > 2 * np.median(error)


def sampson_px(x0: np.ndarray, x1: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Sampson distance (pixels) of matches x0 (N, 2) <-> x1 (N, 2) under x1^T F x0 = 0."""
    h0 = np.column_stack([x0, np.ones(len(x0))])
    h1 = np.column_stack([x1, np.ones(len(x1))])
    Fx0, Ftx1 = h0 @ F.T, h1 @ F
    num = np.einsum("ij,ij->i", h1, Fx0) ** 2
    return np.sqrt(num / (Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2))


@pytest.mark.parametrize("preset, i, j", [("drive", 5, 8), ("drive", 150, 152), ("sweep", 0, 6)])
def test_orb_matches_obey_the_ground_truth_epipolar_geometry(preset, i, j):
    camera = synth.camera_for()
    truth = synth.trajectory_for(preset)
    renderer = Renderer(scene(preset), camera)
    images = [as_u8(renderer.render(truth.T_world_cam[k]).image) for k in (i, j)]
    orb = cv2.ORB_create(2000)
    (k0, d0), (k1, d1) = (orb.detectAndCompute(im, None) for im in images)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d0, d1)
    x0 = np.array([k0[m.queryIdx].pt for m in matches])
    x1 = np.array([k1[m.trainIdx].pt for m in matches])
    T_1_0 = np.linalg.inv(truth.T_world_cam[j]) @ truth.T_world_cam[i]
    R, t = T_1_0[:3, :3], T_1_0[:3, 3]
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    K_inv = np.linalg.inv(camera.K)
    error = sampson_px(x0, x1, K_inv.T @ E @ K_inv)
    assert len(matches) > 500
    assert np.median(error) < 1.0
    assert (error < 1.0).sum() > 400


def orb_matches(images):
    orb = cv2.ORB_create(2000)
    (k0, d0), (k1, d1) = (orb.detectAndCompute(im, None) for im in images)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d0, d1)
    x0 = np.array([k0[m.queryIdx].pt for m in matches])
    x1 = np.array([k1[m.trainIdx].pt for m in matches])
    return np.array([k.pt for k in k0]), x0, x1


def ground_truth_F(truth, i, j, camera) -> np.ndarray:
    T_1_0 = np.linalg.inv(truth.T_world_cam[j]) @ truth.T_world_cam[i]
    R, t = T_1_0[:3, :3], T_1_0[:3, 3]
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    K_inv = np.linalg.inv(camera.K)
    return K_inv.T @ E @ K_inv


def at(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    return mask[
        np.clip(np.round(xy[:, 1]).astype(int), 0, h - 1),
        np.clip(np.round(xy[:, 0]).astype(int), 0, w - 1),
    ]


@pytest.mark.parametrize("preset, i", [("drive_foliage", 100), ("sweep_foliage", 0)])
def test_dense_regions_attract_orb_and_breed_wrong_matches(preset, i):
    """Measured at seed 0: 89% / 73% of the keypoints lie in the dense regions; of the matches
    there, 68% / 89% are off the true epipolar line by > 2 px, against 6% / 5% elsewhere."""
    camera = synth.camera_for()
    truth = synth.trajectory_for(preset)
    sc = scene(preset)
    renderer = Renderer(sc, camera)
    views = [renderer.render(truth.T_world_cam[k]) for k in (i, i + 3)]
    dense = np.array([p.dense for p in sc.planes] + [False])[views[0].plane]
    keypoints, x0, x1 = orb_matches([as_u8(v.image) for v in views])
    assert at(dense, keypoints).mean() > 0.6
    wrong = sampson_px(x0, x1, ground_truth_F(truth, i, i + 3, camera)) > 2.0
    in_dense = at(dense, x0)
    assert wrong[in_dense].mean() > 0.5
    assert wrong[~in_dense].mean() < 0.15


@pytest.mark.parametrize("plain", ["drive", "sweep"])
def test_foliage_twin_keeps_the_plain_layout_and_the_plain_preset_has_no_dense_surface(plain):
    twin = scene(f"{plain}_foliage")
    assert not any(p.dense for p in scene(plain).planes)
    assert any(p.dense for p in twin.planes)
    key = lambda p: tuple(np.round(np.concatenate([p.corner, p.edge_u, p.edge_v]), 9))
    twin_geometry = {key(p) for p in twin.planes}
    assert all(key(p) in twin_geometry for p in scene(plain).planes)


@pytest.mark.parametrize("preset", ["drive", "sweep"])
def test_image_motion_is_moderate_and_every_view_is_rich_in_corners(preset):
    """Ground-truth flow (from the rendered depth) and ORB coverage over the whole path."""
    camera = synth.camera_for()
    truth = synth.trajectory_for(preset)
    renderer = Renderer(scene(preset), camera)
    orb = cv2.ORB_create(2000)
    for i in range(0, 300, 60):
        view = renderer.render(truth.T_world_cam[i])
        v, u = np.mgrid[0 : camera.height : 8, 0 : camera.width : 8]
        z = view.depth[::8, ::8]
        seen = np.isfinite(z)
        points = np.stack(
            [(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], -1
        )[seen]
        T = np.linalg.inv(truth.T_world_cam[i + 1]) @ truth.T_world_cam[i]
        moved = camera.project(points @ T[:3, :3].T + T[:3, 3])
        flow = np.hypot(moved[:, 0] - u[seen], moved[:, 1] - v[seen])
        assert 1.0 < np.median(flow) < 20.0, f"frame {i}"
        xy = np.array([k.pt for k in orb.detect(as_u8(view.image), None)])
        cells = np.unique((xy[:, 1] // (camera.height / 4)) * 4 + xy[:, 0] // (camera.width / 4))
        assert len(xy) > 1500 and len(cells) >= 11, (
            f"frame {i}: {len(xy)} keypoints in {len(cells)} cells"
        )
    first_second = truth.subset(np.arange(round(1 / (truth.timestamps[1] - truth.timestamps[0]))))
    assert first_second.path_length() > 0.3  # the odometry initializes from parallax


def test_cli_renders_a_sequence_and_reports_an_unknown_preset(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = [
        "synth",
        "--out",
        str(out),
        "--preset",
        "sweep",
        "--frames",
        "2",
        "--width",
        "48",
        "--height",
        "32",
    ]
    assert main([*argv, "--no-progress"]) == 0
    assert len(list((out / "rgb").glob("*.png"))) == 2
    assert (out / "camera.yaml").read_text().startswith("%YAML:1.0")
    assert main(["synth", "--out", str(tmp_path / "bad"), "--preset", "jungle"]) == 1
    assert "drive_foliage" in capsys.readouterr().err


def test_a_render_that_fails_midway_leaves_neither_output_nor_temporary_folder(
    tmp_path, monkeypatch
):
    calls = {"n": 0}
    original = Renderer.render

    def failing(self, T_world_cam):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk on fire")
        return original(self, T_world_cam)

    monkeypatch.setattr(Renderer, "render", failing)
    with pytest.raises(OSError, match="disk on fire"):
        synth.render(tmp_path / "seq", preset="sweep", frames=5, width=32, height=24)
    assert list(tmp_path.iterdir()) == []
