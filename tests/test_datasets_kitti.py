"""KITTI odometry loader: the shared clips 07 and 06, and malformed copies of a tiny layout."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pyvslam.datasets import open_sequence
from pyvslam.datasets.kitti import KittiSequence
from pyvslam.errors import DatasetError

P0 = "P0: 700 0 20 0 0 710 10 0 0 0 1 0"  # 40x20 frames: the principal point in the middle


def make_kitti(root: Path, seq: str = "03", n: int = 5, poses: int | None = 5) -> Path:
    """A tiny KITTI layout under root/KITTI with n 40x20 gray frames and ``poses`` gt rows."""
    folder = root / "KITTI" / "sequences" / seq
    (folder / "image_0").mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(folder / "image_0" / f"{i:06d}.png"), np.full((20, 40), i, np.uint8))
    (folder / "times.txt").write_text("".join(f"{0.1 * i:e}\n" for i in range(n)))
    (folder / "calib.txt").write_text(P0 + "\nP1: 700 0 20 -380 0 710 10 0 0 0 1 0\n")
    if poses is not None:
        (root / "KITTI" / "poses").mkdir(parents=True)
        rows = [f"1 0 0 {i} 0 1 0 0 0 0 1 {2 * i}" for i in range(poses)]
        (root / "KITTI" / "poses" / f"{seq}.txt").write_text("\n".join(rows) + "\n")
    return folder


def test_kitti07_shared_clip(shared_data):
    seq = open_sequence("KITTI/07", data_root=shared_data)
    assert seq.family == "KITTI" and len(seq) == 160
    cam = seq.camera
    assert (cam.width, cam.height) == (1226, 370)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (707.0912, 707.0912, 601.8873, 183.1104)
    assert not cam.is_distorted
    assert seq.timestamps[0] == 0.0 and seq.timestamps[-1] == pytest.approx(16.53376)
    assert seq.right_image_dir is None
    gt = seq.ground_truth
    assert len(gt) == 160
    np.testing.assert_array_equal(gt.timestamps, seq.timestamps)
    np.testing.assert_allclose(gt.T_world_cam[0], np.eye(4), atol=1e-9)
    last = np.loadtxt(shared_data / "KITTI" / "poses" / "07.txt")[159].reshape(3, 4)
    np.testing.assert_array_equal(gt.T_world_cam[159, :3], last)
    frame = seq.frame(159)
    assert frame.image.shape == (370, 1226) and frame.timestamp == seq.timestamps[159]


def test_kitti06_shared_clip_has_right_images(shared_data):
    seq = open_sequence("KITTI/6", data_root=shared_data)
    assert seq.name == "KITTI/06" and len(seq) == 51 and len(seq.ground_truth) == 51
    assert seq.right_image_dir == shared_data / "KITTI" / "sequences" / "06" / "image_1"
    assert seq.timestamps[-1] == pytest.approx(5.195994)
    assert seq.frame(50).image.shape == (370, 1226)


def test_tiny_layout(tmp_path):
    make_kitti(tmp_path, n=5, poses=8)  # extra pose rows beyond the frames are ignored
    seq = KittiSequence(tmp_path / "KITTI", "3")
    assert len(seq) == 5 and (seq.camera.width, seq.camera.height) == (40, 20)
    assert (seq.camera.fx, seq.camera.fy, seq.camera.cx) == (700.0, 710.0, 20.0)
    np.testing.assert_array_equal(seq.ground_truth.positions[4], [4.0, 0.0, 8.0])
    assert seq.frame(2).image[0, 0] == 2
    assert KittiSequence(tmp_path, "03").folder == seq.folder  # a data root works too


def test_no_poses_means_no_ground_truth(tmp_path):
    make_kitti(tmp_path, seq="15", poses=None)
    assert open_sequence("KITTI/15", data_root=tmp_path).ground_truth is None


def test_missing_sequence_message(tmp_path):
    with pytest.raises(DatasetError) as info:
        open_sequence("KITTI/07", data_root=tmp_path)
    assert str(info.value).startswith(
        f"image_0 not found in {tmp_path}/KITTI/sequences/07; run "
        "`python -m pyvslam download KITTI/07`"
    )


def test_fewer_poses_than_frames(tmp_path):
    make_kitti(tmp_path, n=5, poses=3)
    with pytest.raises(DatasetError, match="3 poses for 5 frames") as info:
        KittiSequence(tmp_path / "KITTI", "03")
    assert "poses/03.txt" in str(info.value)


def test_count_mismatch(tmp_path):
    folder = make_kitti(tmp_path, n=5)
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")
    with pytest.raises(DatasetError, match="3 timestamps for 5 images") as info:
        KittiSequence(tmp_path / "KITTI", "03")
    assert str(folder / "times.txt") in str(info.value)


@pytest.mark.parametrize(
    "filename, text, line, words",
    [
        ("times.txt", "0.0\n0.1\n0.05\n0.3\n0.4\n", 3, "goes backwards"),
        ("times.txt", "0.0\n0.1\nnan\n0.3\n0.4\n", 3, "NaN or infinite"),
        ("times.txt", "0.0\n0.1\n0.2\nzero\n0.4\n", 4, "expected numbers"),
        ("calib.txt", P0 + "\nP1: 1 2 3\n", 2, "expected 'P1:' and 12 numbers"),
        ("calib.txt", P0.replace("710", "inf") + "\n", 1, "NaN or infinite"),
    ],
)
def test_malformed_rows_name_file_and_line(tmp_path, filename, text, line, words):
    folder = make_kitti(tmp_path)
    (folder / filename).write_text(text)
    with pytest.raises(DatasetError, match=words) as info:
        KittiSequence(tmp_path / "KITTI", "03")
    assert f"{folder / filename}:{line}:" in str(info.value)


def test_malformed_pose_row(tmp_path):
    make_kitti(tmp_path)
    poses = tmp_path / "KITTI" / "poses" / "03.txt"
    rows = poses.read_text().splitlines()
    rows[2] = "1 0 0 2 0 1 0 0 0 0 1 2 7"
    poses.write_text("\n".join(rows) + "\n")
    with pytest.raises(DatasetError, match=f"{poses}:3: expected 12 numbers"):
        KittiSequence(tmp_path / "KITTI", "03")


def test_calib_without_p0_and_empty_index(tmp_path):
    folder = make_kitti(tmp_path)
    (folder / "calib.txt").write_text("P1: 700 0 300 -380 0 710 180 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=f"{folder / 'calib.txt'}: no P0 row"):
        KittiSequence(tmp_path / "KITTI", "03")
    (folder / "times.txt").write_text("")
    with pytest.raises(DatasetError, match=f"{folder / 'times.txt'}: no timestamps found"):
        KittiSequence(tmp_path / "KITTI", "03")


def test_empty_image_folder(tmp_path):
    folder = make_kitti(tmp_path)
    for p in (folder / "image_0").iterdir():
        p.unlink()
    with pytest.raises(DatasetError, match=f"{folder / 'image_0'}: no images found"):
        KittiSequence(tmp_path / "KITTI", "03")


def test_undecodable_image_fails_at_read_time(tmp_path):
    folder = make_kitti(tmp_path)
    (folder / "image_0" / "000003.png").write_bytes(b"\x89PNG broken")
    seq = KittiSequence(tmp_path / "KITTI", "03")
    assert seq.frame(2).image.shape == (20, 40)
    with pytest.raises(DatasetError, match="000003.png does not decode"):
        seq.frame(3)
