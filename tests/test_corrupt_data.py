"""Corrupted data: each case has a documented behaviour (docs/robustness.md), tested here.

Per-frame damage (a zero-byte or truncated PNG, an image of the wrong size, a file listed in
rgb.txt but missing) is *skipped and counted*: the run goes on and records the frame as
SKIPPED with the reason. Damage to a whole sequence (NaN/inf in calibration or ground truth, a
corrupt camera file, a corrupt ONNX model) *stops before the first frame* with a one-line
message naming the file, and leaves no results folder behind. A corrupt download archive is
removed and nothing half-extracted is left.
"""

from __future__ import annotations

import io as _io
import json
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest

import pyvslam
from pyvslam import cli
from pyvslam import io as pio
from pyvslam.datasets import open_sequence
from pyvslam.datasets.download import extract_into_place
from pyvslam.datasets.registry import demo_path
from pyvslam.errors import CameraError, DatasetError, DownloadError, FilterError
from pyvslam.filters import make_filter
from semantic_filter.yolo_onnx import DEFAULT_MODEL

DEMO = demo_path()
# The VO needs about 5 frames of parallax to initialize, so the damage comes after a clean stretch.
N_FRAMES = 18
ZERO, TRUNCATED, WRONG_SIZE, MISSING = 10, 11, 12, 13  # the damaged frames
DUPLICATE = 15  # has the same timestamp as frame 14


def make_tum_clip(folder: Path, n: int = N_FRAMES) -> list[float]:
    """A TUM-layout copy of the first ``n`` demo frames (PNG, rgb.txt, groundtruth, camera)."""
    (folder / "rgb").mkdir(parents=True)
    demo_times = pio.read_times(DEMO / "times.txt")
    stamps = [float(t) + 100.0 for t in demo_times[:n]]
    for i in range(n):
        image = cv2.imread(str(DEMO / "images" / f"{i:06d}.jpg"), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(folder / "rgb" / f"{i:06d}.png"), image)
    gt = pio.read_tum(DEMO / "groundtruth.txt")
    pio.write_tum(folder / "groundtruth.txt",
                  type(gt)(gt.timestamps[:n] + 100.0, gt.T_world_cam[:n]))
    (folder / "camera.yaml").write_text((DEMO / "camera.yaml").read_text())
    write_rgb_txt(folder, stamps)
    return stamps


def write_rgb_txt(folder: Path, stamps: list[float]) -> None:
    rows = [f"{t:.6f} rgb/{i:06d}.png" for i, t in enumerate(stamps)]
    (folder / "rgb.txt").write_text("# timestamp filename\n" + "\n".join(rows) + "\n")


def damage(folder: Path, stamps: list[float]) -> None:
    """Break frames ZERO..MISSING in four ways, and give DUPLICATE its neighbour's timestamp."""
    rgb = folder / "rgb"
    (rgb / f"{ZERO:06d}.png").write_bytes(b"")
    data = (rgb / f"{TRUNCATED:06d}.png").read_bytes()
    (rgb / f"{TRUNCATED:06d}.png").write_bytes(data[: len(data) // 3])
    small = cv2.imread(str(rgb / f"{WRONG_SIZE:06d}.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(rgb / f"{WRONG_SIZE:06d}.png"), cv2.resize(small, (613, 185)))
    (rgb / f"{MISSING:06d}.png").unlink()
    stamps = list(stamps)
    stamps[DUPLICATE] = stamps[DUPLICATE - 1]
    write_rgb_txt(folder, stamps)


@pytest.fixture(scope="module")
def damaged_run(tmp_path_factory):
    """One real run over the damaged clip (shared by the tests below: the VO is slow)."""
    folder = tmp_path_factory.mktemp("clip") / "damaged"
    damage(folder, make_tum_clip(folder))
    out = folder.parent / "out"
    result = pyvslam.run(str(folder), out=out)
    return folder, out, result


def test_damaged_frames_are_skipped_and_counted(damaged_run):
    _folder, out, result = damaged_run
    record = json.loads((out / "run.json").read_text())
    assert record["partial"] is False
    assert record["frames_total"] == record["frames_processed"] == N_FRAMES
    skipped = [f["index"] for f in record["frames"] if f["state"] == "SKIPPED"]
    assert skipped == [ZERO, TRUNCATED, WRONG_SIZE, MISSING]
    assert record["counts"]["SKIPPED"] == 4 == result.counts["SKIPPED"]
    reasons = {f["index"]: f["error"] for f in record["frames"] if f["state"] == "SKIPPED"}
    assert "empty (0 bytes)" in reasons[ZERO] and f"{ZERO:06d}.png" in reasons[ZERO]
    assert "does not decode" in reasons[TRUNCATED]
    assert "613x185" in reasons[WRONG_SIZE] and "1226x370" in reasons[WRONG_SIZE]
    assert "not found" in reasons[MISSING] and f"{MISSING:06d}.png" in reasons[MISSING]


def test_damaged_run_trajectory_covers_only_readable_frames(damaged_run):
    _folder, out, result = damaged_run
    record = json.loads((out / "run.json").read_text())
    traj = pio.read_tum(out / "trajectory.tum")
    assert len(traj) == record["frames_posed"] == result.n_posed
    readable = {round(f["timestamp"], 6) for f in record["frames"] if f["state"] != "SKIPPED"}
    assert {round(float(t), 6) for t in traj.timestamps} <= readable
    assert result.n_posed >= 4, "the clean frames before the damage should initialize and track"


def test_duplicated_timestamps_load_and_both_frames_are_processed(damaged_run):
    folder, _out, result = damaged_run
    seq = open_sequence(str(folder))
    assert seq.timestamps[DUPLICATE] == seq.timestamps[DUPLICATE - 1]
    states = {f["index"]: f["state"] for f in result.frames}
    assert states[DUPLICATE] != "SKIPPED" and states[DUPLICATE - 1] != "SKIPPED"


def _cli_run(argv: list[str], capsys) -> tuple[int, str]:
    code = cli.main(["run", "--no-progress", *argv])
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(
    "filename, old, new, words",
    [
        ("groundtruth.txt", None, "nan", "NaN or infinite"),
        ("groundtruth.txt", None, "inf", "NaN or infinite"),
        ("camera.yaml", "707.0912", ".nan", "must be finite"),
        ("camera.yaml", "601.8873", "inf", "must be finite"),
        ("rgb.txt", None, "nan", "NaN or infinite"),
    ],
)
def test_non_finite_sequence_files_stop_before_the_run(tmp_path, capsys, filename, old, new, words):
    folder = tmp_path / "clip"
    make_tum_clip(folder, n=3)
    path = folder / filename
    lines = path.read_text().splitlines()
    if old is None:  # replace the first number of the second data row
        row = next(i for i, text in enumerate(lines) if not text.startswith("#")) + 1
        lines[row] = " ".join([new, *lines[row].split()[1:]])
    else:
        row = next(i for i, text in enumerate(lines) if old in text)
        lines[row] = lines[row].replace(old, new)
    path.write_text("\n".join(lines) + "\n")
    code, err = _cli_run(["--seq", str(folder), "--out", str(tmp_path / "out")], capsys)
    assert code == 1 and err.count("\n") == 0
    assert f"{path}:{row + 1}" in err and words in err
    assert not (tmp_path / "out").exists(), "nothing may be written before the inputs are valid"


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_non_finite_kitti_calibration_is_rejected_with_line(tmp_path, value):
    seq = tmp_path / "KITTI" / "sequences" / "07"
    (seq / "image_0").mkdir(parents=True)
    image = cv2.imread(str(DEMO / "images" / "000000.jpg"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(seq / "image_0" / "000000.png"), image)
    (seq / "times.txt").write_text("0.0\n")
    numbers = ["707.09", "0", "601.88", "0", "0", "707.09", "183.11", "0", "0", "0", "1", "0"]
    numbers[2] = value
    (seq / "calib.txt").write_text("P0: " + " ".join(numbers) + "\n")
    with pytest.raises(DatasetError, match=r"calib\.txt:1: NaN or infinite"):
        open_sequence("KITTI/07", data_root=tmp_path)


def _tgz(members: dict[str, bytes]) -> bytes:
    buffer = _io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, _io.BytesIO(data))
    return buffer.getvalue()


@pytest.mark.parametrize("cut", ["zero", "half", "garbage", "tail"])
def test_corrupt_archive_is_removed_and_leaves_nothing(tmp_path, cut):
    good = _tgz({"seq/rgb.txt": b"1.0 rgb/a.png\n", "seq/rgb/a.png": bytes(range(256)) * 400})
    data = {"zero": b"", "half": good[: len(good) // 2], "garbage": b"\x1f\x8b" + b"\x00" * 99,
            "tail": good[:-30]}[cut]
    archive = tmp_path / "seq.tgz.part"
    archive.write_bytes(data)
    target = tmp_path / "seq"
    with pytest.raises(DownloadError, match="not a valid .tgz archive"):
        extract_into_place(archive, target)
    assert not archive.exists() and not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "no half-extracted folder may remain"


def _bad_model(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.onnx"
    if kind == "zero":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(DEFAULT_MODEL.read_bytes()[: 200_000])
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "text":
        path.write_text("this is not a model\n")
    return path  # "missing": never written


@pytest.mark.parametrize("kind", ["zero", "truncated", "garbage", "text", "missing"])
def test_corrupt_onnx_model_is_a_filter_error(tmp_path, kind):
    path = _bad_model(tmp_path, kind)
    with pytest.raises(FilterError, match=str(path).replace(".", r"\.")):
        make_filter("yolo", {"model": str(path)})


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped ONNX model is absent")
def test_corrupt_model_stops_the_cli_before_any_frame(tmp_path, capsys):
    path = _bad_model(tmp_path, "truncated")
    out = tmp_path / "out"
    code, err = _cli_run(["--filter", "yolo", "--filter-arg", f"model={path}", "--out", str(out)],
                         capsys)
    assert code == 1 and err.count("\n") == 0 and str(path) in err
    assert not out.exists()


def test_corrupt_camera_file_given_on_the_command_line(tmp_path, capsys):
    bad = tmp_path / "camera.yaml"
    bad.write_bytes(b"%YAML:1.0\nCamera.fx: [1, 2\n\xff\xfe")
    code, err = _cli_run(["--images", str(DEMO / "images"), "--camera", str(bad),
                          "--out", str(tmp_path / "out")], capsys)
    assert code == 1 and err.count("\n") == 0 and str(bad) in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(CameraError):
        open_sequence(images=DEMO / "images", camera=bad)
