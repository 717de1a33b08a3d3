"""ATE/RPE: known Sim(3)/SE(3) transforms recovered, equality with evo's own CLI, errors, plots."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pyvslam import cli
from pyvslam import io as pio
from pyvslam.commands import eval as eval_command
from pyvslam.errors import ConfigError, EvaluationError
from pyvslam.evaluation import ALIGNMENTS, AteResult, evaluate, evaluate_files
from pyvslam.evaluation.plots import plane_axes, save_plots
from pyvslam.types import Trajectory

R_TEST = Rotation.from_euler("xyz", [10.0, 40.0, -20.0], degrees=True).as_matrix()
T_TEST = np.array([5.0, -2.0, 1.0])
TUM_DIR = "TUM/rgbd_dataset_freiburg3_long_office_household_sparse"


def curve_trajectory(n: int = 100) -> Trajectory:
    """A 3-D spiral with turning orientation: nothing collinear, so alignment is unique."""
    s = np.linspace(0.0, 4.0 * np.pi, n)
    positions = np.stack([10 * np.cos(s), 0.5 * s, 10 * np.sin(s)], axis=1)
    quats = Rotation.from_euler("y", s[:, None]).as_quat()
    return Trajectory(np.arange(n) * 0.1, pio.poses_from_tq(positions, quats))


def transformed(traj: Trajectory, scale: float, noise: float, seed: int = 0) -> Trajectory:
    """``scale * R_TEST * traj + T_TEST`` plus Gaussian position noise (same units as traj)."""
    rng = np.random.default_rng(seed)
    T = traj.T_world_cam.copy()
    T[:, :3, :3] = R_TEST @ T[:, :3, :3]
    T[:, :3, 3] = scale * traj.positions @ R_TEST.T + T_TEST
    T[:, :3, 3] += rng.normal(scale=noise, size=(len(traj), 3))
    return Trajectory(traj.timestamps.copy(), T)


def run_evo(tool: str, kind: str, gt: Path, est: Path, flags: list[str], out: Path) -> dict:
    """Run ``evo_ape``/``evo_rpe`` from the venv; its stats and error array from the zip."""
    exe = Path(sys.executable).with_name(tool)
    exe = str(exe) if exe.exists() else shutil.which(tool)
    assert exe, f"{tool} not installed (it comes with evo)"
    zip_path = out / f"{tool}_{est.stem}.zip"
    subprocess.run(
        [exe, kind, str(gt), str(est), *flags, "--save_results", str(zip_path), "--no_warnings"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    with zipfile.ZipFile(zip_path) as archive:
        stats = json.loads(archive.read("stats.json"))
        with archive.open("error_array.npy") as handle:
            stats["errors"] = np.load(handle)
    return stats


def assert_equals_evo(ours: AteResult, evo_stats: dict) -> None:
    for key in ("rmse", "mean", "median", "std", "max", "min"):
        assert getattr(ours, key) == pytest.approx(evo_stats[key], abs=1e-6), key
    assert ours.n_matched == len(evo_stats["errors"])
    np.testing.assert_allclose(ours.errors, evo_stats["errors"], atol=1e-6, rtol=0)


@pytest.fixture(scope="module")
def kitti_gt(shared_data) -> Trajectory:
    times = pio.read_times(shared_data / "KITTI/sequences/07/times.txt")
    return pio.read_kitti(shared_data / "KITTI/poses/07.txt", times)


# --------------------------------------------------------------------------- known transforms


def test_sim3_recovers_known_scale():
    gt = curve_trajectory()
    est = transformed(gt, scale=0.37, noise=1e-9)
    result = evaluate(est, gt, align="sim3")
    assert result.rmse < 1e-6
    assert result.scale == pytest.approx(1 / 0.37, rel=1e-6)
    assert result.n_matched == len(gt)
    np.testing.assert_allclose(result.est_aligned, gt.positions, atol=1e-6)


def test_se3_recovers_rigid_motion_but_not_scale():
    gt = curve_trajectory()
    rigid = evaluate(transformed(gt, scale=1.0, noise=0.0), gt, align="se3")
    assert rigid.rmse < 1e-9 and rigid.scale == 1.0
    scaled = evaluate(transformed(gt, scale=0.37, noise=0.0), gt, align="se3")
    assert scaled.rmse > 1.0  # SE(3) cannot undo a scale of 0.37 on a 10 m spiral


def test_no_alignment_measures_raw_offset():
    gt = curve_trajectory()
    shifted = Trajectory(gt.timestamps, gt.T_world_cam.copy())
    shifted.T_world_cam[:, :3, 3] += [0.0, 2.0, 0.0]
    result = evaluate(shifted, gt, align="none")
    np.testing.assert_allclose(result.errors, 2.0, atol=1e-12)
    assert result.rmse == pytest.approx(2.0) and result.std == pytest.approx(0.0, abs=1e-12)
    assert result.rpe_rmse == pytest.approx(0.0, abs=1e-12)  # a constant offset has no drift


# --------------------------------------------------------------------------- equality with evo


def test_equals_evo_ape_on_perturbed_kitti07_tum_files(kitti_gt, tmp_path):
    est = transformed(kitti_gt, scale=0.37, noise=0.37 * 0.3, seed=1)
    pio.write_tum(tmp_path / "gt.txt", kitti_gt)
    pio.write_tum(tmp_path / "est.txt", est)
    ours = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt", align="sim3")
    assert_equals_evo(
        ours,
        run_evo("evo_ape", "tum", tmp_path / "gt.txt", tmp_path / "est.txt", ["-as"], tmp_path),
    )
    assert ours.n_matched == 160
    assert ours.scale == pytest.approx(1 / 0.37, rel=0.01)
    assert 0.2 < ours.rmse < 0.8  # 0.3 m per axis of noise: about 0.3 * sqrt(3) = 0.52 m


def test_equals_evo_ape_and_rpe_on_kitti_format_without_times(kitti_gt, tmp_path):
    est = transformed(kitti_gt, scale=2.5, noise=2.5 * 0.2, seed=2)
    pio.write_kitti(tmp_path / "gt.txt", kitti_gt)
    pio.write_kitti(tmp_path / "est.txt", est)
    ours = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt", align="sim3")
    assert_equals_evo(
        ours,
        run_evo("evo_ape", "kitti", tmp_path / "gt.txt", tmp_path / "est.txt", ["-as"], tmp_path),
    )
    rpe = run_evo(
        "evo_rpe",
        "kitti",
        tmp_path / "gt.txt",
        tmp_path / "est.txt",
        ["-as", "--delta", "1", "--delta_unit", "f"],
        tmp_path,
    )
    assert ours.rpe_rmse == pytest.approx(rpe["rmse"], abs=1e-6)
    assert ours.rpe_mean == pytest.approx(rpe["mean"], abs=1e-6)


def test_equals_evo_ape_with_association_on_tum_fr3(shared_data, tmp_path):
    gt_path = shared_data / TUM_DIR / "groundtruth.txt"
    gt = pio.read_tum(gt_path)
    sparse = gt.subset(np.arange(0, len(gt), 20))  # 436 poses, about 5 Hz
    est = transformed(sparse, scale=3.0, noise=3.0 * 0.01, seed=3)
    # 4 ms late (association must pick the nearest pose), plus 5 poses long before the gt starts.
    times = np.concatenate([sparse.timestamps[0] - 100.0 + np.arange(5), sparse.timestamps[5:]])
    est = Trajectory(times + 0.004, est.T_world_cam)
    pio.write_tum(tmp_path / "est.txt", est)
    for align, flags in (("sim3", ["-as"]), ("se3", ["-a"])):
        ours = evaluate_files(tmp_path / "est.txt", gt_path, align=align, max_diff=0.01)
        assert_equals_evo(
            ours, run_evo("evo_ape", "tum", gt_path, tmp_path / "est.txt", flags, tmp_path)
        )
        assert ours.n_matched == len(sparse) - 5
    assert 0.005 < evaluate(est, gt).rmse < 0.03  # 1 cm per axis of noise after Sim(3)


# --------------------------------------------------------------------------- errors


def test_too_few_associated_poses_names_files_and_max_diff(tmp_path):
    gt = curve_trajectory(20)
    est = Trajectory(gt.timestamps[:2] + 0.005, gt.T_world_cam[:2])
    pio.write_tum(tmp_path / "gt.txt", gt)
    pio.write_tum(tmp_path / "est.txt", est)
    with pytest.raises(
        EvaluationError,
        match=r"only 2 poses of .*est.txt.* match .*gt.txt.* "
        r"within max diff 0.01 s; expected at least 3",
    ):
        evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt")
    far = Trajectory(gt.timestamps + 1000.0, gt.T_world_cam)
    with pytest.raises(EvaluationError, match="only 0 poses"):
        evaluate(far, gt, max_diff=0.05)


def test_degenerate_trajectories_give_clear_errors_not_warnings():
    gt = curve_trajectory(30)
    still = Trajectory(gt.timestamps, np.tile(np.eye(4), (30, 1, 1)))
    line = Trajectory(gt.timestamps, np.tile(np.eye(4), (30, 1, 1)))
    line.T_world_cam[:, 0, 3] = np.arange(30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(EvaluationError, match="positions are all equal"):
            evaluate(still, gt)
        with pytest.raises(EvaluationError, match="collinear"):
            evaluate(line, gt)
        assert evaluate(still, gt, align="none").n_matched == 30  # nothing to align: fine


def test_bad_arguments_and_mismatched_formats(tmp_path):
    gt = curve_trajectory(10)
    with pytest.raises(ConfigError, match="align must be one of sim3, se3, none"):
        evaluate(gt, gt, align="sim(3)")
    with pytest.raises(ConfigError, match="max diff must be a time in seconds >= 0; got -0.1"):
        evaluate(gt, gt, max_diff=-0.1)
    pio.write_tum(tmp_path / "gt.tum", gt)
    pio.write_kitti(tmp_path / "est.kitti", gt)
    pio.write_kitti(tmp_path / "short.kitti", gt.subset(np.arange(8)))
    with pytest.raises(EvaluationError, match="without timestamps.*--est-times"):
        evaluate_files(tmp_path / "est.kitti", tmp_path / "gt.tum")
    with pytest.raises(EvaluationError, match="10 poses .* 8.*equal length"):
        evaluate_files(tmp_path / "est.kitti", tmp_path / "short.kitti")
    assert eval_command.ALIGNMENTS == ALIGNMENTS


def test_result_dict_summary_and_shape_check():
    gt = curve_trajectory()
    result = evaluate(transformed(gt, 0.5, 0.01), gt)
    d = json.loads(json.dumps(result.as_dict()))
    assert d["n_matched"] == 100 and d["align"] == "sim3"
    assert d["rmse"] == result.rmse and d["scale"] == pytest.approx(2.0, rel=1e-3)
    assert f"rmse {result.rmse:.4f}" in result.summary()
    with pytest.raises(ValueError, match="errors has shape"):
        AteResult(**{**result.__dict__, "errors": result.errors[:-1]})


# --------------------------------------------------------------------------- plots and CLI


def test_save_plots_writes_two_pngs_on_the_kitti_ground_plane(kitti_gt, tmp_path):
    result = evaluate(transformed(kitti_gt, 0.37, 0.05), kitti_gt)
    assert plane_axes(result.gt_positions) == (0, 2)  # KITTI drives in x-z, y points down
    paths = save_plots(result, tmp_path / "plots", title="KITTI 07")
    assert [p.name for p in paths] == ["trajectory.png", "ate_over_time.png"]
    sizes = [cv2.imread(str(p)).shape[:2] for p in paths]
    assert sizes == [(672, 768), (432, 768)]  # figsize (inches) * 120 dpi
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(p.name for p in paths)


def test_cli_eval_prints_summary_writes_json_and_reports_bad_rows(tmp_path, capsys):
    gt = curve_trajectory()
    pio.write_tum(tmp_path / "gt.txt", gt)
    pio.write_tum(tmp_path / "est.txt", transformed(gt, 0.37, 0.01))
    rc = cli.main(
        [
            "eval",
            "--est",
            str(tmp_path / "est.txt"),
            "--gt",
            str(tmp_path / "gt.txt"),
            "--json",
            str(tmp_path / "ate.json"),
        ]
    )
    expected = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt")
    assert rc == 0
    assert capsys.readouterr().out.strip() == expected.summary()
    assert json.loads((tmp_path / "ate.json").read_text())["rmse"] == expected.rmse
    (tmp_path / "bad.txt").write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    rc = cli.main(["eval", "--est", str(tmp_path / "bad.txt"), "--gt", str(tmp_path / "gt.txt")])
    assert rc == 1
    assert "bad.txt:2: expected 8 values" in capsys.readouterr().err
