"""TUM RGB-D loader: the shared clips, association to ground truth, and malformed folders."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from pyvslam.datasets import open_sequence
from pyvslam.datasets.tum import TUM_CAMERAS, TumSequence, associate, read_tum_trajectory
from pyvslam.errors import CameraError, DatasetError
from pyvslam.types import Trajectory

FR3 = "rgbd_dataset_freiburg3_long_office_household_sparse"
FR2 = "rgbd_dataset_freiburg2_desk_sparse"


def make_tum(folder: Path, n: int = 4, gt: bool = True, size=(32, 24)) -> Path:
    """A tiny TUM-layout folder: n colour PNGs at 10 Hz and a 100 Hz ground truth."""
    (folder / "rgb").mkdir(parents=True)
    rows = ["# color images", "# timestamp filename"]
    for i in range(n):
        t = 100.0 + 0.1 * i
        image = np.full((size[1], size[0], 3), 40 * i, np.uint8)
        cv2.imwrite(str(folder / "rgb" / f"{t:.6f}.png"), image)
        rows.append(f"{t:.6f} rgb/{t:.6f}.png")
    (folder / "rgb.txt").write_text("\n".join(rows) + "\n")
    if gt:
        lines = ["# timestamp tx ty tz qx qy qz qw"]
        for k in range(int(n * 10) + 1):
            t = 100.0 + 0.01 * k + 0.003
            lines.append(f"{t:.4f} {k * 0.1:.3f} 0 0 0 0 0 1")
        (folder / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    return folder


def test_fr3_shared_clip(shared_data):
    seq = open_sequence("TUM/fr3_long_office_household_sparse", data_root=shared_data)
    assert seq.family == "TUM" and len(seq) == 17
    assert seq.timestamps[0] == pytest.approx(1341847980.722988, abs=1e-6)
    assert seq.timestamps[-1] == pytest.approx(1341847996.874766, abs=1e-6)
    assert seq.camera == TUM_CAMERAS[3] and not seq.camera.is_distorted
    assert seq.frame(16).image.shape == (480, 640) and seq.frame(0).image.dtype == np.uint8
    # the first image is 0.067 s before the first gt pose: it is the one left out at 0.02 s
    gt = seq.ground_truth
    assert len(gt) == 16
    np.testing.assert_array_equal(gt.timestamps, seq.timestamps[1:])
    raw = np.loadtxt(shared_data / "TUM" / FR3 / "groundtruth.txt")
    nearest = np.abs(raw[:, 0] - seq.timestamps[5]).argmin()
    np.testing.assert_allclose(gt.T_world_cam[4, :3, 3], raw[nearest, 1:4])


def test_fr2_shared_clip_without_ground_truth(shared_data):
    seq = open_sequence("TUM/freiburg2_desk_sparse", data_root=shared_data)
    assert len(seq) == 20 and seq.ground_truth is None
    assert seq.timestamps[0] == pytest.approx(1311868169.163498, abs=1e-6)
    assert seq.timestamps[-1] == pytest.approx(1311868171.063438, abs=1e-6)
    assert seq.camera.fx == 520.908620 and seq.camera.dist[4] == 0.917205
    assert seq.frame(19).image.shape == (480, 640)


def test_aliases_open_the_same_folder(shared_data):
    names = [
        "TUM/fre3_long_office_household_sparse",
        "TUM/freiburg3_long_office_household_sparse",
        f"TUM/{FR3}",
        "tum/fr3_long_office_household_sparse",
    ]
    folders = {open_sequence(n, data_root=shared_data).folder for n in names}
    assert folders == {shared_data / "TUM" / FR3}


def test_wider_time_tolerance_keeps_every_image(shared_data):
    seq = open_sequence(
        "TUM/fr3_long_office_household_sparse", data_root=shared_data, max_time_diff=0.1
    )
    assert len(seq.ground_truth) == 17


def test_read_tum_trajectory_rotation(tmp_path):
    path = tmp_path / "traj.txt"
    s = np.sqrt(0.5)  # 90 degrees about z
    path.write_text(f"# comment\n1.0 1 2 3 0 0 {s} {s}\n\n2.0 4 5 6 0 0 0 2\n")
    traj = read_tum_trajectory(path)
    np.testing.assert_allclose(
        traj.T_world_cam[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12
    )
    np.testing.assert_allclose(
        traj.T_world_cam[1],
        np.diag([1.0, 1, 1, 1]) + np.pad(np.array([[4.0], [5], [6]]), ((0, 1), (3, 0))),
    )
    np.testing.assert_array_equal(traj.timestamps, [1.0, 2.0])


@pytest.mark.parametrize(
    "row, words",
    [
        ("2.0 1 2 3 0 0 0", "expected at least 8 fields"),
        ("2.0 1 2 3 0 0 0 1 9", "expected 8 numbers"),
        ("2.0 1 x 3 0 0 0 1", "expected numbers"),
        ("2.0 1 nan 3 0 0 0 1", "NaN or infinite"),
        ("2.0 1 2 3 0 0 0 0", "quaternion qx qy qz qw is zero"),
        ("0.5 1 2 3 0 0 0 1", "goes backwards"),
    ],
)
def test_read_tum_trajectory_rejects(tmp_path, row, words):
    path = tmp_path / "traj.txt"
    path.write_text(f"# t tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n{row}\n")
    with pytest.raises(DatasetError, match=words) as info:
        read_tum_trajectory(path)
    assert f"{path}:3:" in str(info.value)


def test_empty_trajectory(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("# only a comment\n")
    with pytest.raises(DatasetError, match=f"{path}: no .* found"):
        read_tum_trajectory(path)


def test_associate_nearest_within_bound():
    gt = Trajectory(np.array([0.0, 1.0, 2.0]), np.tile(np.eye(4), (3, 1, 1)))
    gt.T_world_cam[:, 0, 3] = [10, 11, 12]
    out = associate(gt, np.array([-0.5, 0.99, 1.6, 2.01, 5.0]), 0.05)
    np.testing.assert_array_equal(out.timestamps, [0.99, 2.01])
    np.testing.assert_array_equal(out.positions[:, 0], [11, 12])


def test_tiny_folder_and_ground_truth(tmp_path):
    folder = make_tum(tmp_path / "rgbd_dataset_freiburg1_tiny", size=(640, 480))
    seq = TumSequence(folder)
    assert seq.camera == TUM_CAMERAS[1] and len(seq) == 4 and len(seq.ground_truth) == 4
    # the gt pose nearest 100.1 is at 100.103 (x = 1.0)
    assert seq.ground_truth.positions[1, 0] == pytest.approx(1.0)
    assert seq.frame(3).image[0, 0] == 120


def test_camera_yaml_in_folder_wins(tmp_path):
    folder = make_tum(tmp_path / "synthetic_run")
    with pytest.raises(CameraError, match="no camera for .*synthetic_run"):
        TumSequence(folder)
    (folder / "camera.yaml").write_text(
        "%YAML:1.0\nCamera.fx: 20\nCamera.fy: 20\nCamera.cx: 16\nCamera.cy: 12\nCamera.k1: 0\n"
        "Camera.k2: 0\nCamera.p1: 0\nCamera.p2: 0\nCamera.width: 32\nCamera.height: 24\n"
    )
    seq = TumSequence(folder)
    assert (seq.camera.fx, seq.camera.width) == (20.0, 32)
    assert seq.frame(0).image.shape == (24, 32)


def test_missing_sequence_message(tmp_path):
    with pytest.raises(DatasetError) as info:
        open_sequence("TUM/fre1_room", data_root=tmp_path)
    assert str(info.value) == (
        f"rgb.txt not found in {tmp_path}/TUM/rgbd_dataset_freiburg1_room; run "
        "`python -m pyvslam download TUM/fre1_room` or pass --data-root"
    )


def rgb_rejection(tmp_path: Path, lines: list[str]) -> DatasetError:
    folder = make_tum(tmp_path / "rgbd_dataset_freiburg3_bad", gt=False)
    (folder / "rgb.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as info:
        TumSequence(folder)
    return info.value


def test_rgb_txt_rejections(tmp_path):
    path = tmp_path / "rgbd_dataset_freiburg3_bad" / "rgb.txt"
    err = rgb_rejection(tmp_path, ["# header", "100.0 rgb/100.000000.png", "100.1"])
    assert f"{path}:3:" in str(err) and "expected at least 2 fields" in str(err)
    shutil.rmtree(tmp_path / "rgbd_dataset_freiburg3_bad")
    err = rgb_rejection(tmp_path, ["100.0 rgb/a.png", "99.0 rgb/b.png"])
    assert f"{path}:2:" in str(err) and "goes backwards" in str(err)
    shutil.rmtree(tmp_path / "rgbd_dataset_freiburg3_bad")
    err = rgb_rejection(tmp_path, ["inf rgb/a.png"])
    assert f"{path}:1:" in str(err) and "NaN or infinite" in str(err)
    shutil.rmtree(tmp_path / "rgbd_dataset_freiburg3_bad")
    err = rgb_rejection(tmp_path, ["# nothing"])
    assert f"{path}: no " in str(err)


def test_undecodable_image_fails_at_read_time(tmp_path):
    folder = make_tum(tmp_path / "rgbd_dataset_freiburg3_x", size=(640, 480))
    (folder / "rgb" / "100.200000.png").write_bytes(b"not a png")
    seq = TumSequence(folder)  # opening reads no image
    assert seq.frame(1).image.shape == (480, 640)
    with pytest.raises(DatasetError, match=r"100\.200000\.png does not decode"):
        seq.frame(2)
