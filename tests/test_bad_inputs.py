"""Unusual inputs get a clear answer: a one-line error and a non-zero exit, never a traceback, a
crash or a silent exit 0 with nothing done.

Each test gives one kind of bad input to the command line or the Python API and checks the
answer: the exception type and the words that say what was expected, or the exit status and the
single ``error:`` line the command line prints for it.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import pyvslam
from pyvslam import cli
from pyvslam import config as cfg
from pyvslam.camera import Camera
from pyvslam.datasets import FolderSequence, open_sequence
from pyvslam.datasets.camera_file import read_camera_settings
from pyvslam.errors import (
    CameraError,
    ConfigError,
    DatasetError,
    SetupError,
    UsageError,
)
from pyvslam.odometry import VisualOdometry
from pyvslam.types import Frame
from tests.test_datasets_folder import CAMERA  # a 64x48 pinhole camera file

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "data" / "demo" / "kitti07"


def write_camera(path: Path, **changes: str) -> Path:
    """CAMERA with ``Camera.<key>: value`` lines replaced (or added)."""
    lines = [line for line in CAMERA.splitlines() if line.split(":")[0][7:] not in changes]
    lines += [f"Camera.{key}: {value}" for key, value in changes.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def make_clip(folder: Path, names: list[str], size=(64, 48), value=None) -> Path:
    """folder/images/<name> gray frames (frame i is filled with i, or noise) and a camera."""
    images = folder / "images"
    images.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i, name in enumerate(names):
        w, h = size
        image = np.full((h, w), i if value is None else value, np.uint8)
        if value is None:
            image = image + rng.integers(0, 50, (h, w), dtype=np.uint8)
        cv2.imwrite(str(images / name), image)
    write_camera(folder / "camera.yaml")
    return images


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    """(exit status, stderr) of ``python -m pyvslam ARGV`` run in this process."""
    rc = cli.main(argv)
    return rc, capsys.readouterr().err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ----------------------------------------------------------------------------- config ranges


def test_twin_radius_zero_is_refused_not_a_crash(tmp_path):
    """The repeated-keypoint kernel divided by the radius and crashed (exit 139)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for value in ("0", "-1"):
        out = tmp_path / f"r{value}"
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "pyvslam",
                "run",
                "--set",
                f"features.twin_radius_px={value}",
                "--out",
                str(out),
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env=env,
            timeout=120,
            check=False,
        )
        assert proc.returncode == 1, proc.stderr
        line = one_error_line(proc.stderr)
        assert "'features.twin_radius_px' must be in (0, 10000]" in line
        assert not (out / ".lock").exists()


def test_repeated_keypoints_refuses_a_radius_that_is_not_positive():
    from pyvslam.frontend.features import repeated_keypoints
    from pyvslam.types import Keypoints

    rng = np.random.default_rng(1)
    kps = Keypoints(
        points_xy=rng.uniform(0, 100, (10, 2)).astype(np.float32),
        sizes=np.full(10, 31, np.float32),
        octaves=np.zeros(10, np.int32),
        angles=np.zeros(10, np.float32),
        responses=np.ones(10, np.float32),
        descriptors=rng.integers(0, 256, (10, 32), dtype=np.uint8),
    )
    assert repeated_keypoints(kps, 60.0, 20).shape == (10,)
    for radius in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="radius_px must be > 0"):
            repeated_keypoints(kps, radius, 20)


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("features.n_features", "-5", "[1, 100000]"),
        ("features.n_features", "0", "[1, 100000]"),
        ("features.scale_factor", "1.0", "(1, 2]"),
        ("features.scale_factor", "0.5", "(1, 2]"),
        ("features.n_levels", "0", "[1, 16]"),
        ("features.n_levels", "100", "[1, 16]"),
        ("features.grid_cell_px", "0", "[4, 4096]"),
        ("features.fast_threshold", "-1", "[1, 254]"),
        ("features.edge_threshold", "1000", "[1, 100]"),
        ("backend.fixed_keyframes", "0", "[1, 999]"),
        ("backend.window_size", "1", "[2, 1000]"),
        ("backend.deferred_s", "-1", "[0, 3600]"),
        ("backend.deferred_s", "inf", "[0, 3600]"),
        ("tracking.ratio", "inf", "(0, 1]"),
    ],
)
def test_out_of_range_values_name_key_value_and_range(key, value, expected):
    with pytest.raises(ConfigError) as info:
        cfg.override(cfg.VOConfig(), {key: value})
    assert f"config key {key!r} must be in {expected}, got " in str(info.value)


def numeric_keys():
    """(dotted key, field, default) of every int or float config key."""
    for section in dataclasses.fields(cfg.VOConfig):
        sub = getattr(cfg.VOConfig(), section.name)
        for f in dataclasses.fields(sub):
            value = getattr(sub, f.name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                yield f"{section.name}.{f.name}", f, value


def test_nan_and_inf_are_refused_for_every_float_key():
    floats = [key for key, _, value in numeric_keys() if isinstance(value, float)]
    assert len(floats) == 28
    for key in floats:
        with pytest.raises(ConfigError, match="NaN"):
            cfg.override(cfg.VOConfig(), {key: "nan"})
        with pytest.raises(ConfigError, match="must be in .*got inf"):
            cfg.override(cfg.VOConfig(), {key: "inf"})


def test_every_numeric_key_declares_a_range_holding_its_default():
    keys = list(numeric_keys())
    assert len(keys) == 78
    for key, f, value in keys:
        rng = f.metadata.get("range")
        assert rng is not None, f"{key} has no range"
        assert rng.holds(value), f"{key} default {value} outside {rng}"


def test_keys_that_limit_each_other_are_checked():
    with pytest.raises(ConfigError, match="'backend.fixed_keyframes' .8. must be smaller than"):
        cfg.override(cfg.VOConfig(), {"backend.fixed_keyframes": 8})
    with pytest.raises(ConfigError, match="'features.min_fast_threshold' .30. must be at most"):
        cfg.override(cfg.VOConfig(), {"features.min_fast_threshold": 30})
    built = cfg.VOConfig(features=cfg.FeatureConfig(n_features=-5))  # not through override
    with pytest.raises(ConfigError, match="'features.n_features' must be in"):
        VisualOdometry(Camera(64, 48, 60, 60, 32, 24), built)


def test_max_reprojection_px_is_gone():
    with pytest.raises(ConfigError, match="unknown config key 'mapping.max_reprojection_px'"):
        cfg.override(cfg.VOConfig(), {"mapping.max_reprojection_px": 2.5})


def test_edge_threshold_that_covers_the_image_is_refused():
    camera = Camera(64, 48, 60, 60, 32, 24)
    with pytest.raises(ConfigError, match="'features.edge_threshold' .30. leaves no room"):
        VisualOdometry(camera, {"features.edge_threshold": 30})


def test_duplicated_key_in_a_config_file(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("features:\n  n_features: 100\n  n_features: 200\n")
    with pytest.raises(ConfigError, match=r"mine.yaml:3: key 'n_features' is given twice"):
        cfg.load_yaml(path)


# ----------------------------------------------------------------------------- image folders


def test_numbered_frames_are_read_in_number_order(tmp_path):
    images = make_clip(tmp_path / "clip", [f"{i}.png" for i in range(40)])
    seq = FolderSequence(images)
    assert [p.name for p in seq.image_paths] == [f"{i}.png" for i in range(40)]
    assert [int(seq.frame(i).image.min()) for i in (0, 2, 10, 39)] == [0, 2, 10, 39]


def test_names_that_give_no_order_are_refused(tmp_path):
    images = make_clip(tmp_path / "clip", ["left.png", "right.png", "3.png"])
    with pytest.raises(DatasetError, match="image names give no frame order"):
        FolderSequence(images)


def test_two_files_with_one_number_are_refused(tmp_path):
    images = make_clip(tmp_path / "clip", ["1.png", "01.png"])
    with pytest.raises(DatasetError, match="carry the same frame number"):
        FolderSequence(images)


# ----------------------------------------------------------------------------- set-up


@pytest.mark.parametrize(
    ("camera", "message"),
    [
        ({"width": "80"}, "image is 64x48, camera expects 80x48"),
        ({"width": "48", "height": "64", "cx": "24", "cy": "32"}, "width and height swapped"),
    ],
)
def test_camera_of_another_size_stops_before_the_first_frame(tmp_path, capsys, camera, message):
    images = make_clip(tmp_path / "clip", [f"{i:06d}.png" for i in range(5)])
    write_camera(tmp_path / "clip" / "camera.yaml", **camera)
    out = tmp_path / "out"
    rc, err = run_cli(["run", "--images", str(images), "--out", str(out), "--no-progress"], capsys)
    assert rc == 1 and message in one_error_line(err)
    assert not out.exists()  # stopped before the results folder was made


def test_float_tiff_frames_stop_before_the_first_frame(tmp_path):
    images = make_clip(tmp_path / "clip", ["000000.png"])
    (images / "000000.png").unlink()
    cv2.imwrite(str(images / "000000.tif"), np.full((48, 64), 0.5, np.float32))
    with pytest.raises(SetupError, match="expected an 8- or 16-bit integer image, got float32"):
        pyvslam.run(images=images, write=False)


def test_a_run_that_poses_nothing_exits_non_zero_with_the_reason(tmp_path, capsys):
    images = make_clip(tmp_path / "clip", [f"{i:06d}.png" for i in range(4)], value=0)
    out = tmp_path / "out"
    rc, err = run_cli(["run", "--images", str(images), "--out", str(out), "--no-progress"], capsys)
    line = one_error_line(err)
    assert rc == 1 and "no frame was posed (4 NOT_INITIALIZED)" in line
    assert (out / "run.json").is_file() and not (out / ".lock").exists()


def test_twelve_bit_data_in_sixteen_bit_files_is_scaled_by_its_depth(tmp_path):
    images = make_clip(tmp_path / "clip", ["0.png", "1.png"])
    twelve = np.tile(np.linspace(0, 4095, 64).astype(np.uint16), (48, 1))
    for name in ("0.png", "1.png"):
        cv2.imwrite(str(images / name), twelve)
    image = FolderSequence(images).frame(1).image
    assert image.max() == 255 and image.min() == 0  # not >> 8 to 0..15


# ----------------------------------------------------------------------------- camera files


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"fx": "0.001"}, "field of view"),
        ({"cx": "5000"}, "principal point cx=5000.0 lies outside the image"),
        ({"k1": "50"}, "distortion k1=50.0 is beyond what a lens has"),
        ({"type": '"KannalaBrandt8"'}, "Camera.type 'KannalaBrandt8' is not supported"),
    ],
)
def test_implausible_camera_files_are_refused(tmp_path, changes, message):
    path = write_camera(tmp_path / "camera.yaml", **changes)
    with pytest.raises(CameraError, match="camera.yaml") as info:
        read_camera_settings(path)
    assert message in str(info.value)


def test_duplicated_key_in_a_camera_file(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text(CAMERA + "Camera.fx: 61.0\n")
    with pytest.raises(
        CameraError,
        match=r"camera.yaml:12: Camera.fx is given twice .first on line 2",
    ):
        read_camera_settings(path)


# ----------------------------------------------------------------------------- Python API


def test_run_takes_a_path_as_the_sequence(tmp_path):
    images = make_clip(tmp_path / "clip", ["0.png"])
    seq = open_sequence(images.parent)
    assert seq.family == "folder" and len(seq) == 1
    with pytest.raises(DatasetError, match="sequence path .*missing not found"):
        pyvslam.run(tmp_path / "missing", write=False)


def test_visual_odometry_takes_a_dict_as_run_does():
    vo = VisualOdometry(Camera(64, 48, 60, 60, 32, 24), {"features.n_features": 300})
    assert vo.config.features.n_features == 300
    with pytest.raises(ConfigError, match="config must be a VOConfig, a dict"):
        VisualOdometry(Camera(64, 48, 60, 60, 32, 24), 5)


def test_process_refuses_what_it_cannot_use():
    vo = VisualOdometry(Camera(64, 48, 60, 60, 32, 24), {"backend.helper_process": False})
    black = np.zeros((48, 64), np.uint8)
    with pytest.raises(DatasetError, match=r"expected a uint8 gray image of shape \(48, 64\)"):
        vo.process(Frame(0, 0.0, np.zeros((64, 48), np.uint8)))
    with pytest.raises(DatasetError, match="must be finite"):
        vo.process(Frame(0, float("nan"), black))
    with pytest.raises(TypeError, match="takes a Frame"):
        vo.process(black)
    vo.process(Frame(0, 1.0, black))
    with pytest.raises(DatasetError, match="not before the previous frame's"):
        vo.process(Frame(1, 0.5, black))
    vo.finish()
    with pytest.raises(UsageError, match="process.. after finish"):
        vo.process(Frame(2, 2.0, black))


@pytest.mark.parametrize("seed", [-1, 2**40, 1.5])
def test_seeds_outside_the_rng_range_are_refused(tmp_path, capsys, seed):
    with pytest.raises(ConfigError, match=r"seed must be an integer in \[0, 2147483647\]"):
        pyvslam.run(write=False, seed=seed)


def test_evaluate_takes_trajectory_files_and_says_what_it_takes():
    from pyvslam.errors import EvaluationError
    from pyvslam.evaluation import evaluate

    gt_file = DEMO / "groundtruth.txt"
    result = evaluate(gt_file, str(gt_file), align="se3")
    assert result.n_matched == 100 and result.rmse < 1e-9
    with pytest.raises(
        EvaluationError,
        match="est must be a pyvslam.types.Trajectory or a trajectory file path, got list",
    ):
        evaluate([1, 2, 3], gt_file)


# ----------------------------------------------------------------------------- messages


def test_messages_say_what_kind_of_path_was_expected(tmp_path, capsys):
    rc, err = run_cli(
        ["run", "--video", str(tmp_path), "--camera", str(DEMO / "camera.yaml")], capsys
    )
    assert rc == 1 and "is a folder; expected a file" in one_error_line(err)
    rc, err = run_cli(
        ["eval", "--est", str(tmp_path), "--gt", str(DEMO / "groundtruth.txt")], capsys
    )
    assert rc == 1 and "is a folder; expected a file" in one_error_line(err)
    rc, err = run_cli(["run", "--seq", str(tmp_path / "nothing")], capsys)
    assert rc == 1 and "sequence path" in one_error_line(err) and "not found" in err


def test_a_kitti_sequence_folder_given_as_a_path(tmp_path):
    folder = tmp_path / "KITTI" / "sequences" / "04"
    (folder / "image_0").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(folder / "image_0" / f"{i:06d}.png"), np.full((48, 64), i, np.uint8))
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")
    (folder / "calib.txt").write_text("P0: 60 0 32 0 0 60 24 0 0 0 1 0\n")
    seq = open_sequence(str(folder))
    assert seq.family == "KITTI" and seq.name == "KITTI/04" and len(seq) == 3
    loose = tmp_path / "copy_of_04"
    folder.rename(loose)
    with pytest.raises(DatasetError, match="looks like a KITTI sequence"):
        open_sequence(str(loose))


def test_ground_truth_of_another_time_says_so(tmp_path):
    images = make_clip(tmp_path / "clip", ["0.png", "1.png", "2.png"])
    (tmp_path / "clip" / "groundtruth.txt").write_text(
        "".join(f"{1000 + i} 0 0 {i} 0 0 0 1\n" for i in range(3))
    )
    with pytest.raises(
        DatasetError,
        match=r"groundtruth.txt: no pose lies within 0.02 s of an "
        r"image; its poses span 1000.000..1002.000 s, the "
        r"images 0.000..0.067 s",
    ):
        FolderSequence(images)


def test_ffmpeg_says_nothing_of_its_own(tmp_path):
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"not a video at all")
    write_camera(tmp_path / "camera.yaml")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("OPENCV_FFMPEG_LOGLEVEL", None)
    proc = subprocess.run(
        [sys.executable, "-m", "pyvslam", "run", "--video", str(video)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1
    expected = (
        f"error: video file {video} cannot be opened (not a video, or a codec the bundled "
        "FFmpeg lacks)"
    )
    assert proc.stderr.splitlines() == [expected]


# ----------------------------------------------------------------------------- results folder


def test_a_vo_refusing_its_setup_leaves_no_lock(tmp_path):
    images = make_clip(tmp_path / "clip", ["0.png", "1.png"])
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="leaves no room to detect"):
        pyvslam.run(images=images, out=out, config={"features.edge_threshold": 30})
    assert not out.exists()


def test_an_output_path_too_long_for_its_files_is_refused_before_the_first_frame(tmp_path):
    from pyvslam.errors import OutputError
    from pyvslam.results import claim

    # 20 bytes under the limit: the folder itself fits, its files' temporary names do not
    folder, target = tmp_path.absolute(), 4096 - 20
    while len(str(folder)) < target:
        folder = folder / ("d" * min(200, target - len(str(folder)) - 1))
    assert len(os.fsencode(str(folder))) == target
    with pytest.raises(OutputError, match="is too long: its files' paths would be"):
        claim(folder)
    assert not folder.exists()


def test_written_files_and_folders_follow_the_umask(tmp_path):
    from pyvslam.io import atomic_write, make_temp_dir

    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "a.txt") as fh:
            fh.write("x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
        assert make_temp_dir(tmp_path, "t").stat().st_mode & 0o777 == 0o755
        os.umask(0o027)
        with atomic_write(tmp_path / "b.txt") as fh:
            fh.write("x")
        assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


def test_synth_folders_follow_the_umask(tmp_path):
    from pyvslam.datasets import synth

    old = os.umask(0o022)
    try:
        out = synth.render(tmp_path / "s", frames=2, width=64, height=48)
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o755
    assert (out / "groundtruth.txt").stat().st_mode & 0o777 == 0o644


# ----------------------------------------------------------------------------- filters


class RaisingFilter:
    """A user's filter whose keep() fails (imported by name: ``tests.test_bad_inputs:...``)."""

    name = "raising"

    def keep(self, image, points_xy, sizes):
        raise RuntimeError("my filter broke")


class OddStatsFilter:
    """A user's filter whose stats() hold something run.json cannot."""

    name = "odd_stats"

    def keep(self, image, points_xy, sizes):
        return np.ones(len(points_xy), bool)

    def stats(self):
        return {"kept": 3, "when": object()}


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("RaisingFilter", "filter 'raising': keep() raised RuntimeError: my filter broke"),
        ("OddStatsFilter", "stats() returned 'when': object, which run.json cannot hold"),
    ],
)
def test_a_filters_own_failure_is_one_line_and_run_json_is_written(tmp_path, capsys, name, message):
    out = tmp_path / "out"
    argv = ["run", "--filter", f"tests.test_bad_inputs:{name}", "--max-frames", "2"]
    rc, err = run_cli([*argv, "--out", str(out), "--no-progress"], capsys)
    assert rc == 1 and message in one_error_line(err)
    assert '"partial": true' in (out / "run.json").read_text()  # the frames so far are kept


def test_a_filter_module_with_a_syntax_error(tmp_path, capsys, monkeypatch):
    (tmp_path / "broken_filter_mod.py").write_text("def keep(:\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    rc, err = run_cli(
        ["run", "--filter", "broken_filter_mod:Thing", "--out", str(tmp_path / "out")], capsys
    )
    line = one_error_line(err)
    assert rc == 1 and "cannot import module 'broken_filter_mod' (SyntaxError" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            {"n": "1001"},
            "patch size n=1001 must be odd (the keypoint is its centre pixel) and at most 129 px",
        ),
        ({"n": "34"}, "patch size n=34 must be odd"),
    ],
)
def test_absurd_ggcm_arguments_are_refused(args, message):
    from pyvslam.errors import FilterError
    from pyvslam.filters import make_filter

    with pytest.raises(FilterError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_filter("ggcm", args)
    assert make_filter("ggcm", {"n": "129"}).n == 129


@pytest.mark.parametrize(("key", "value"), [("conf", "1.5"), ("conf", "-0.1"), ("iou", "nan")])
def test_yolo_scores_outside_zero_to_one_are_refused(key, value):
    from pyvslam.errors import FilterError
    from pyvslam.filters import make_filter

    with pytest.raises(FilterError, match=rf"{key}={value}: expected a number in \[0, 1\]"):
        make_filter("yolo", {key: value})


def test_semantic_filter_show_refuses_a_frame_out_of_range_and_a_picture_type(tmp_path, capsys):
    from semantic_filter.__main__ import main as sf_main

    rc = sf_main(["show", "--seq", "demo", "--frame", "5000", "--out", str(tmp_path / "a.png")])
    assert rc == 1 and "--frame 5000: demo has frames 0..99" in one_error_line(
        capsys.readouterr().err
    )
    rc = sf_main(["show", "--seq", "demo", "--out", str(tmp_path / "a.xyz")])
    assert rc == 1 and "a.xyz: expected a .png" in one_error_line(capsys.readouterr().err)
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- ablate


def run_ablate(out: Path, args: list[str], capsys) -> tuple[int, str]:
    """``ablate ARGS`` into ``out``: serial, 3 frames per run, no progress bar."""
    common = ["--max-frames", "3", "--out", str(out), "--executor", "serial", "--no-progress"]
    return run_cli(["ablate", *args, *common], capsys)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seq", "KITTI/99"], "KITTI sequence '99' is not one of 00..21"),
        (["--seq", "demo", "--filters", "none,ggcm:n=1000"], "patch size n=1000 must be odd"),
        (["--seq", "demo", "--set", "features.n_features=-5"], "'features.n_features' must be"),
        (["--seq", "demo", "--base-seed", "-3"], "seed must be an integer"),
    ],
)
def test_ablate_checks_every_input_before_the_first_run(tmp_path, capsys, extra, message):
    rc, err = run_ablate(tmp_path / "abl", [*extra, "--runs", "2"], capsys)
    assert rc == 1 and message in one_error_line(err)
    assert not (tmp_path / "abl" / "runs").exists()


def test_ablate_exits_non_zero_when_a_run_failed(tmp_path, capsys):
    filters = "none,tests.test_bad_inputs:RaisingFilter"
    rc, err = run_ablate(
        tmp_path / "abl", ["--seq", "demo", "--filters", filters, "--runs", "1"], capsys
    )
    assert rc == 1 and "1 of 2 runs failed" in one_error_line(err)
    assert (tmp_path / "abl" / "report.md").is_file()


# ----------------------------------------------------------------------------- downloads, synth


def test_download_refuses_a_base_url_that_is_no_url(tmp_path, capsys):
    rc, err = run_cli(
        ["download", "TUM/fr1_xyz", "--data-root", str(tmp_path), "--base-url", "notaurl"], capsys
    )
    assert rc == 1 and "--base-url 'notaurl' is not a URL" in one_error_line(err)
    rc, err = run_cli(
        ["download", "TUM/fr1_xyz", "--data-root", str(tmp_path), "--sha256", "xyz"], capsys
    )
    assert rc == 1 and "is not a sha256 digest" in one_error_line(err)


def test_download_and_synth_into_a_folder_that_cannot_be_made(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    rc, err = run_cli(
        [
            "download",
            "TUM/fr1_xyz",
            "--data-root",
            str(blocker / "data"),
            "--base-url",
            "http://127.0.0.1:9/none",
        ],
        capsys,
    )
    assert rc == 1 and "cannot create the download folder" in one_error_line(err)
    rc, err = run_cli(
        [
            "synth",
            "--out",
            str(blocker / "s"),
            "--frames",
            "2",
            "--width",
            "64",
            "--height",
            "48",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 1 and "cannot write synth output" in one_error_line(err)


def test_synth_refuses_a_size_it_has_no_memory_for(tmp_path, capsys, monkeypatch):
    from pyvslam.datasets.synth import writer

    monkeypatch.setattr(writer, "available_memory", lambda: 8 * 2**30)
    rc, err = run_cli(
        ["synth", "--out", str(tmp_path / "s"), "--width", "20000", "--height", "20000"], capsys
    )
    assert rc == 1 and one_error_line(err) == (
        "error: synth 20000x20000: rendering needs about 52.3 GiB of memory, 8.0 GiB is "
        "available; choose a smaller --width/--height"
    )
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("seed", ["-1", str(2**40)])
def test_synth_refuses_a_seed_outside_the_rng_range(tmp_path, capsys, seed):
    rc, err = run_cli(["synth", "--out", str(tmp_path / "s"), "--seed", seed], capsys)
    assert rc == 1 and "seed must be an integer in [0, 2147483647]" in one_error_line(err)
