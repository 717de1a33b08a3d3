"""Image-folder and video sequences, and the demo clip."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pyvslam.datasets import open_sequence
from pyvslam.datasets.folder import FolderSequence
from pyvslam.datasets.video import VideoSequence
from pyvslam.errors import CameraError, ConfigError, DatasetError

CAMERA = """%YAML:1.0
Camera.fx: 50.0
Camera.fy: 50.0
Camera.cx: 31.5
Camera.cy: 23.5
Camera.k1: 0.0
Camera.k2: 0.0
Camera.p1: 0.0
Camera.p2: 0.0
Camera.width: 64
Camera.height: 48
"""


def make_folder(clip: Path, n: int = 6, fps_line: str = "") -> Path:
    """clip/images/*.png (value 10*i, out of name order on disk) and clip/camera.yaml."""
    images = clip / "images"
    images.mkdir(parents=True)
    for i in reversed(range(n)):
        cv2.imwrite(str(images / f"frame_{i:03d}.png"), np.full((48, 64, 3), 10 * i, np.uint8))
    (clip / "camera.yaml").write_text(CAMERA + fps_line)
    return images


def test_demo_clip_is_the_default():
    seq = open_sequence()
    assert seq.name == "demo/kitti07" and seq.family == "folder"
    assert len(seq) == 100 and (seq.camera.width, seq.camera.height) == (1226, 370)
    assert seq.camera.fx == 707.0912
    assert seq.timestamps[0] == 0.0 and seq.timestamps[1] == pytest.approx(0.1038752)
    gt = seq.ground_truth
    assert len(gt) == 100
    np.testing.assert_array_equal(gt.timestamps, seq.timestamps)
    assert seq.frame(99).image.shape == (370, 1226)
    assert open_sequence("demo").image_paths == seq.image_paths


def test_demo_matches_kitti07_ground_truth(shared_data):
    demo = open_sequence("demo")
    kitti = open_sequence("KITTI/07", data_root=shared_data)
    np.testing.assert_allclose(
        demo.ground_truth.positions, kitti.ground_truth.positions[:100], atol=2e-6
    )
    np.testing.assert_allclose(demo.timestamps, kitti.timestamps[:100], atol=1e-6)


def test_folder_sorted_by_name_with_fps_timestamps(tmp_path):
    images = make_folder(tmp_path / "clip", fps_line="Camera.fps: 20\n")
    seq = open_sequence(images=images)
    assert len(seq) == 6 and seq.ground_truth is None
    assert [seq.frame(i).image[0, 0] for i in range(6)] == [0, 10, 20, 30, 40, 50]
    np.testing.assert_allclose(seq.timestamps, np.arange(6) / 20.0)


def test_folder_default_fps_and_times_inside(tmp_path):
    images = make_folder(tmp_path / "clip")
    np.testing.assert_allclose(FolderSequence(images).timestamps, np.arange(6) / 30.0)
    (images / "times.txt").write_text("".join(f"{1.5 + i}\n" for i in range(6)))
    assert FolderSequence(images).timestamps[-1] == 6.5


def test_folder_with_times_and_ground_truth_beside(tmp_path):
    images = make_folder(tmp_path / "clip")
    (tmp_path / "clip" / "times.txt").write_text("".join(f"{0.5 * i}\n" for i in range(6)))
    gt = "".join(f"{0.5 * i + 0.004} {i} 0 0 0 0 0 1\n" for i in range(0, 6, 2))
    (tmp_path / "clip" / "groundtruth.txt").write_text(gt)
    seq = FolderSequence(images)
    np.testing.assert_array_equal(seq.ground_truth.timestamps, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(seq.ground_truth.positions[:, 0], [0, 2, 4])


def test_folder_count_mismatch(tmp_path):
    images = make_folder(tmp_path / "clip")
    times = tmp_path / "clip" / "times.txt"
    times.write_text("0\n1\n")
    with pytest.raises(DatasetError, match="2 timestamps for 6 images") as info:
        FolderSequence(images)
    assert str(times) in str(info.value)


def test_folder_needs_a_camera(tmp_path):
    images = make_folder(tmp_path / "clip")
    (tmp_path / "clip" / "camera.yaml").unlink()
    with pytest.raises(CameraError, match="pass --camera FILE"):
        FolderSequence(images)
    other = tmp_path / "cam.yaml"
    other.write_text(CAMERA)
    assert open_sequence(images=images, camera=other).camera.fx == 50.0


def test_camera_size_mismatch_is_reported(tmp_path):
    images = make_folder(tmp_path / "clip")
    (tmp_path / "clip" / "camera.yaml").write_text(CAMERA.replace("64", "640"))
    with pytest.raises(DatasetError, match="image is 64x48, camera expects 640x48"):
        FolderSequence(images).frame(0)


def test_only_one_source(tmp_path):
    with pytest.raises(ConfigError):
        open_sequence("demo", images=tmp_path)


def write_video(path: Path, n: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (64, 48))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((48, 64, 3), 20 * i, np.uint8))
    writer.release()


def test_video_sequence(tmp_path):
    video = tmp_path / "clip.avi"
    write_video(video, 8)
    (tmp_path / "camera.yaml").write_text(CAMERA)
    seq = open_sequence(video=video)
    assert seq.family == "video" and len(seq) == 8
    np.testing.assert_allclose(seq.timestamps, np.arange(8) / 15.0)  # the container's fps

    def which(i: int) -> int:  # frame i is flat gray 20*i, give or take MJPG rounding
        return round(seq.frame(i).image.mean() / 20)

    assert [which(i) for i in range(8)] == list(range(8))
    assert which(2) == 2  # seeking back
    assert which(6) == 6  # seeking forward
    seq.close()
    assert which(7) == 7  # reopened after close


def test_video_fps_from_camera_file_and_errors(tmp_path):
    video = tmp_path / "clip.avi"
    write_video(video, 3)
    cam = tmp_path / "cam.yaml"
    cam.write_text(CAMERA + "Camera.fps: 5\n")
    assert VideoSequence(video, camera_file=cam).timestamps[-1] == pytest.approx(0.4)
    with pytest.raises(CameraError, match="no camera for video"):
        VideoSequence(video)
    with pytest.raises(DatasetError, match="not found"):
        VideoSequence(tmp_path / "missing.mp4", camera_file=cam)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(DatasetError, match="junk.mp4"):
        VideoSequence(junk, camera_file=cam)


def test_paths_as_names(tmp_path):
    images = make_folder(tmp_path / "clip")
    assert open_sequence(str(tmp_path / "clip")).image_paths == FolderSequence(images).image_paths
    assert len(open_sequence(str(images))) == 6
    tum = tmp_path / "synth_run"
    tum.mkdir()
    (tum / "rgb.txt").write_text(
        "".join(f"{i}.0 ../clip/images/frame_00{i}.png\n" for i in range(3))
    )
    (tum / "camera.yaml").write_text(CAMERA)
    seq = open_sequence(str(tum))
    assert seq.family == "TUM" and len(seq) == 3 and seq.frame(2).image[0, 0] == 20
    video = tmp_path / "v.avi"
    write_video(video, 2)
    assert open_sequence(str(video), camera=tmp_path / "clip" / "camera.yaml").family == "video"
    with pytest.raises(DatasetError, match="sequence path .*nothing_here not found"):
        open_sequence(str(tmp_path / "nothing_here"))
