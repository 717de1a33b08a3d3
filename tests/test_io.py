"""Trajectory, point-cloud and JSON files: round-trips, malformed rows, atomic replacement."""

from __future__ import annotations

import io
import json
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pyvslam import io as pio
from pyvslam.errors import DatasetError, EvaluationError, TrajectoryFileError
from pyvslam.types import TrackState, Trajectory


def random_trajectory(n: int = 7, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    quats = Rotation.random(n, random_state=seed).as_quat()
    T = pio.poses_from_tq(rng.normal(scale=50.0, size=(n, 3)), quats)
    return Trajectory(1341847980.722988 + np.cumsum(rng.uniform(0.01, 0.1, n)), T)


def assert_same_poses(a: Trajectory, b: Trajectory, tol: float = 1e-9) -> None:
    assert len(a) == len(b)
    np.testing.assert_allclose(a.T_world_cam, b.T_world_cam, atol=tol, rtol=0)


# --------------------------------------------------------------------------- conversions


def test_pose_quaternion_round_trip_and_sign():
    traj = random_trajectory(20)
    positions, quats = pio.tq_from_poses(traj.T_world_cam)
    assert np.all(quats[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(pio.poses_from_tq(positions, quats), traj.T_world_cam, atol=1e-12)


# --------------------------------------------------------------------------- TUM


def test_tum_round_trip(tmp_path):
    traj = random_trajectory()
    path = tmp_path / "est.txt"
    pio.write_tum(path, traj)
    back = pio.read_tum(path)
    np.testing.assert_allclose(back.timestamps, traj.timestamps, atol=1e-6, rtol=0)
    assert_same_poses(back, traj)
    assert len(path.read_text().splitlines()) == len(traj)


def test_tum_written_file_reads_in_evo(tmp_path):
    from evo.tools import file_interface

    traj = random_trajectory()
    pio.write_tum(tmp_path / "est.txt", traj)
    evo_traj = file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt"))
    np.testing.assert_allclose(evo_traj.positions_xyz, traj.positions, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.stack(evo_traj.poses_se3), traj.T_world_cam, atol=1e-9)


def test_tum_stream_with_comments_blank_lines_and_commas():
    text = "# timestamp tx ty tz qx qy qz qw\n\n1.0 1 2 3 0 0 0 1\n2.0,4,5,6,0,0,0,1  # end\n"
    traj = pio.read_tum(io.StringIO(text))
    np.testing.assert_array_equal(traj.timestamps, [1.0, 2.0])
    np.testing.assert_array_equal(traj.positions, [[1, 2, 3], [4, 5, 6]])


def test_tum_nearly_unit_quaternion_is_normalized():
    traj = pio.read_tum(io.StringIO("0 0 0 0 0 0 0 1.001\n"))
    np.testing.assert_allclose(traj.T_world_cam[0], np.eye(4), atol=1e-12)


@pytest.mark.parametrize(
    "bad_row, expected",
    [
        ("3 1 2 3 0 0 1", "expected 8 values"),
        ("3 1 2 x 0 0 0 1", "expected numbers"),
        ("3 1 2 nan 0 0 0 1", "NaN or inf"),
        ("3 1 2 inf 0 0 0 1", "NaN or inf"),
        ("3 1 2 3 0 0 0 2", "norm 2"),
        ("3 1 2 3 0 0 0 0", "norm 0"),
        ("0.5 1 2 3 0 0 0 1", "before the previous"),
    ],
)
def test_tum_malformed_row_names_stream_and_line(bad_row, expected):
    text = "# header\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n" + bad_row + "\n"
    with pytest.raises(TrajectoryFileError, match=f"<stream>:4: .*{expected}"):
        pio.read_tum(io.StringIO(text))


def test_tum_malformed_file_names_path_and_line(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryFileError, match=rf"{path}:2: expected 8 values"):
        pio.read_tum(path)


def test_trajectory_file_error_is_both_dataset_and_evaluation_error(tmp_path):
    missing = tmp_path / "nope.txt"
    for family in (DatasetError, EvaluationError):
        with pytest.raises(family, match="nope.txt not found"):
            pio.read_tum(missing)


def test_tum_reader_agrees_with_dataset_loader(shared_data):
    tum = pytest.importorskip("pyvslam.datasets.tum")
    gt_path = (
        shared_data / "TUM/rgbd_dataset_freiburg3_long_office_household_sparse/groundtruth.txt"
    )
    ours = pio.read_tum(gt_path)
    theirs = tum.read_tum_trajectory(gt_path)
    assert len(ours) == 8710
    np.testing.assert_array_equal(ours.timestamps, theirs.timestamps)
    np.testing.assert_allclose(ours.T_world_cam, theirs.T_world_cam, atol=1e-12)


# --------------------------------------------------------------------------- KITTI


def test_kitti_round_trip_with_and_without_times(tmp_path):
    traj = random_trajectory()
    path = tmp_path / "07.txt"
    pio.write_kitti(path, traj)
    assert all(len(line.split()) == 12 for line in path.read_text().splitlines())
    indexed = pio.read_kitti(path)
    np.testing.assert_array_equal(indexed.timestamps, np.arange(len(traj)))
    assert_same_poses(indexed, traj)
    timed = pio.read_kitti(path, traj.timestamps)
    np.testing.assert_array_equal(timed.timestamps, traj.timestamps)


def test_kitti_reads_shared_ground_truth(shared_data):
    times = pio.read_times(shared_data / "KITTI/sequences/07/times.txt")
    gt = pio.read_kitti(shared_data / "KITTI/poses/07.txt", times)
    assert len(gt) == 160
    np.testing.assert_allclose(gt.T_world_cam[0], np.eye(4), atol=1e-5)
    assert gt.timestamps[1] == pytest.approx(0.1038752)


def test_kitti_malformed_rows_and_counts():
    good = "1 0 0 0 0 1 0 0 0 0 1 0\n"
    with pytest.raises(TrajectoryFileError, match="<stream>:2: expected 12 values"):
        pio.read_kitti(io.StringIO(good + "1 0 0 0 0 1 0 0 0 0 1\n"))
    with pytest.raises(TrajectoryFileError, match="<stream>:2: .*not a rotation"):
        pio.read_kitti(io.StringIO(good + "2 0 0 0 0 1 0 0 0 0 1 0\n"))
    with pytest.raises(TrajectoryFileError, match="<stream>:2: .*not a rotation"):
        pio.read_kitti(io.StringIO(good + "-1 0 0 0 0 1 0 0 0 0 1 0\n"))  # a reflection
    with pytest.raises(TrajectoryFileError, match="2 poses but 3 timestamps"):
        pio.read_kitti(io.StringIO(good * 2), np.array([0.0, 0.1, 0.2]))
    with pytest.raises(TrajectoryFileError, match="<stream>:1: expected one timestamp"):
        pio.read_times(io.StringIO("0.1 0.2\n"))


def test_read_trajectory_detects_format_by_columns(tmp_path):
    traj = random_trajectory()
    pio.write_tum(tmp_path / "a.tum", traj)
    pio.write_kitti(tmp_path / "a.kitti", traj)
    (tmp_path / "times.txt").write_text("".join(f"{t:.6f}\n" for t in traj.timestamps))
    assert_same_poses(pio.read_trajectory(tmp_path / "a.tum"), traj)
    kitti = pio.read_trajectory(tmp_path / "a.kitti", tmp_path / "times.txt")
    np.testing.assert_allclose(kitti.timestamps, traj.timestamps, atol=1e-6)
    (tmp_path / "bad.txt").write_text("1 2 3 4 5 6 7\n")
    with pytest.raises(TrajectoryFileError, match="has 7 values; expected 8 .TUM. or 12 .KITTI."):
        pio.read_trajectory(tmp_path / "bad.txt")
    with pytest.raises(TrajectoryFileError, match="applies to KITTI files only"):
        pio.read_trajectory(tmp_path / "a.tum", tmp_path / "times.txt")


# --------------------------------------------------------------------------- PLY and JSON


@pytest.mark.parametrize("with_colors", [False, True])
def test_ply_round_trip(tmp_path, with_colors):
    rng = np.random.default_rng(1)
    points = rng.normal(size=(50, 3))
    colors = rng.integers(0, 256, size=(50, 3), dtype=np.uint8) if with_colors else None
    pio.write_ply(tmp_path / "map.ply", points, colors)
    text = (tmp_path / "map.ply").read_text()
    assert "element vertex 50" in text
    back_points, back_colors = pio.read_ply(tmp_path / "map.ply")
    np.testing.assert_allclose(back_points, points, rtol=1e-8, atol=1e-12)
    if with_colors:
        np.testing.assert_array_equal(back_colors, colors)
    else:
        assert back_colors is None


def test_ply_rejects_bad_colors_and_truncated_files(tmp_path):
    with pytest.raises(ValueError, match=r"colors must be \(2, 3\) uint8"):
        pio.write_ply(tmp_path / "x.ply", np.zeros((2, 3)), np.zeros((2, 3), np.float32))
    assert not (tmp_path / "x.ply").exists()
    pio.write_ply(tmp_path / "x.ply", np.zeros((3, 3)))
    truncated = "\n".join((tmp_path / "x.ply").read_text().splitlines()[:-1])
    with pytest.raises(TrajectoryFileError, match="promises 3 vertices, file has 2"):
        pio.read_ply(io.StringIO(truncated))


def test_json_converts_numpy_paths_enums_and_nan(tmp_path):
    obj = {
        "rmse": np.float64(0.25),
        "n": np.int32(7),
        "errors": np.array([0.5, 1.5]),
        "states": {TrackState.OK: 3, TrackState.LOST: 1},
        "state": TrackState.LOST,
        "path": tmp_path / "run",
        "missing": float("nan"),
        "pair": (1, 2),
    }
    pio.write_json(tmp_path / "run.json", obj)
    back = json.loads((tmp_path / "run.json").read_text())
    assert back == {
        "rmse": 0.25,
        "n": 7,
        "errors": [0.5, 1.5],
        "states": {"OK": 3, "LOST": 1},
        "state": "LOST",
        "path": str(tmp_path / "run"),
        "missing": None,
        "pair": [1, 2],
    }


# --------------------------------------------------------------------------- atomic writes


def test_atomic_write_keeps_old_file_when_writer_raises(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("old contents\n")
    with pytest.raises(RuntimeError, match="mid-way"), pio.atomic_write(path) as handle:
        handle.write("new partial contents\n" * 1000)
        raise RuntimeError("crashed mid-way")
    assert path.read_text() == "old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.txt"]


def test_atomic_write_leaves_no_temporary_file_wherever_an_interrupt_lands(tmp_path):
    """A Ctrl-C raised at each line of the writer in turn (from before the temporary file exists
    to after its rename): the destination holds the old or the new contents, nothing else is left.

    Only the lines of ``pyvslam/io.py`` are interrupted: one inside a lock of the standard library
    would leave that lock held, which no real Ctrl-C that ends the program has to care about."""
    path = tmp_path / "traj.txt"
    path.write_text("old\n")

    def interrupt_at(k: int):
        count = 0

        def tracer(frame, event, arg):
            nonlocal count
            if event == "line" and frame.f_code.co_filename == pio.__file__:
                count += 1
                if count == k:
                    raise KeyboardInterrupt(f"line {k}")
            return tracer

        return tracer

    finished = False
    for k in range(1, 500):
        sys.settrace(interrupt_at(k))
        try:
            with pio.atomic_write(path) as handle:
                handle.write("new\n")
            finished = True
        except KeyboardInterrupt:
            pass
        finally:
            sys.settrace(None)
        assert path.read_text() in ("old\n", "new\n"), k
        assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.txt"], k
        if finished:
            break
        path.write_text("old\n")
    assert finished and k > 5  # every line of the write was interrupted once


def test_writers_keep_old_file_on_unserializable_or_bad_input(tmp_path):
    path = tmp_path / "run.json"
    pio.write_json(path, {"a": 1})
    with pytest.raises(TypeError):
        pio.write_json(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": 1}
    traj_path = tmp_path / "est.txt"
    pio.write_tum(traj_path, random_trajectory(3))
    before = traj_path.read_text()
    with pytest.raises(ValueError):
        pio.write_tum(traj_path, Trajectory(np.zeros(1), np.full((1, 4, 4), np.nan)))
    assert traj_path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.txt", "run.json"]


def test_atomic_write_binary_and_creates_folder(tmp_path):
    path = tmp_path / "sub" / "dir" / "blob.bin"
    with pio.atomic_write(path, "wb") as handle:
        handle.write(b"\x89PNG")
    assert path.read_bytes() == b"\x89PNG"
    with pytest.raises(ValueError, match="mode must be"), pio.atomic_write(path, "a"):
        pass
