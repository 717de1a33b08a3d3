"""ORB-SLAM3 camera files: both spellings, optional fields, and each rejection with file:line."""

from __future__ import annotations

from pathlib import Path

import pytest

from pyvslam.datasets import read_camera_file
from pyvslam.datasets.camera_file import read_camera_settings
from pyvslam.datasets.registry import demo_path
from pyvslam.errors import CameraError

ORB_SLAM3_V1 = """%YAML:1.0
#--------------------------------------------------------------------------------------------
# Camera Parameters. Adjust them!
#--------------------------------------------------------------------------------------------
File.version: "1.0"
Camera.type: "PinHole"

# Camera calibration and distortion parameters (OpenCV)
Camera1.fx: 517.306408
Camera1.fy: 516.469215
Camera1.cx: 318.643040
Camera1.cy: 255.313989

Camera1.k1: 0.262383
Camera1.k2: -0.953104
Camera1.p1: -0.005358
Camera1.p2: 0.002628
Camera1.k3: 1.163314

Camera.width: 640
Camera.height: 480
Camera.fps: 30
Camera.RGB: 1

IMU.T_b_c1: !!opencv-matrix
   rows: 4
   cols: 4
   dt: f
   data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
ORBextractor.nFeatures: 1000
"""

OLD_STYLE = """%YAML:1.0
Camera.fx: 707.0912
Camera.fy: 707.0912
Camera.cx: 601.8873
Camera.cy: 183.1104
Camera.k1: 0.0
Camera.k2: 0.0
Camera.p1: 0.0
Camera.p2: 0.0
Camera.width: 1226
Camera.height: 370
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    return path


def test_orbslam3_v1_spelling_with_matrices_and_k3(tmp_path):
    settings = read_camera_settings(write(tmp_path, ORB_SLAM3_V1))
    cam = settings.camera
    assert (cam.width, cam.height) == (640, 480)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (517.306408, 516.469215, 318.643040, 255.313989)
    assert cam.dist == (0.262383, -0.953104, -0.005358, 0.002628, 1.163314)
    assert settings.fps == 30.0


def test_old_spelling_without_k3_or_fps(tmp_path):
    settings = read_camera_settings(write(tmp_path, OLD_STYLE))
    assert settings.camera.fx == 707.0912 and settings.camera.dist == (0.0,) * 5
    assert settings.fps is None


def test_demo_camera_file():
    cam = read_camera_file(demo_path() / "camera.yaml")
    assert (cam.width, cam.height, cam.fx, cam.cx, cam.cy) == (
        1226,
        370,
        707.0912,
        601.8873,
        183.1104,
    )


def replace_line(text: str, key: str, new: str) -> str:
    return "\n".join(new if line.startswith(key + ":") else line for line in text.splitlines())


@pytest.mark.parametrize(
    "key, new, line, words",
    [
        ("Camera.fx", "Camera.fx: 0.0", 2, "focal length fx must be positive"),
        ("Camera.fy", "Camera.fy: -5", 3, "focal length fy must be positive"),
        ("Camera.cx", "Camera.cx: .nan", 4, "must be finite"),
        ("Camera.cy", "Camera.cy: .inf", 5, "must be finite"),
        ("Camera.k1", "Camera.k1: abc", 6, "must be a number"),
        ("Camera.width", "Camera.width: 0", 10, "width must be a positive integer"),
        ("Camera.height", "Camera.height: 370.5", 11, "height must be a positive integer"),
    ],
)
def test_bad_values_name_file_and_line(tmp_path, key, new, line, words):
    path = write(tmp_path, replace_line(OLD_STYLE, key, new))
    with pytest.raises(CameraError) as info:
        read_camera_file(path)
    assert f"{path}:{line}:" in str(info.value)
    assert words in str(info.value)


@pytest.mark.parametrize("field", ["fx", "cy", "p2", "width", "height"])
def test_missing_field(tmp_path, field):
    path = write(tmp_path, replace_line(OLD_STYLE, f"Camera.{field}", "# removed"))
    with pytest.raises(CameraError, match=f"missing field Camera.{field} ") as info:
        read_camera_file(path)
    assert str(path) in str(info.value)


def test_missing_file_and_not_yaml(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        read_camera_file(tmp_path / "nope.yaml")
    bad = write(tmp_path, "%YAML:1.0\nCamera.fx: [1, 2\nCamera.fy: 3\n")
    with pytest.raises(CameraError, match=f"{bad}:\\d+: not a YAML settings file"):
        read_camera_file(bad)
    with pytest.raises(CameraError, match="found no mapping"):
        read_camera_file(write(tmp_path, "- just\n- a list\n"))


def test_bad_fps(tmp_path):
    path = write(tmp_path, OLD_STYLE + "Camera.fps: 0\n")
    with pytest.raises(CameraError, match=f"{path}:12: fps must be positive"):
        read_camera_settings(path)
