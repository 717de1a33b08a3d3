"""The real thing: ``ablate --preset smoke`` on the shared KITTI 06 clip, report checked."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from pyvslam.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def smoke(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ablation")
    rc = main(["ablate", "--preset", "smoke", "--data-root", str(shared_data), "--jobs", "2",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


def test_smoke_runs_every_job(smoke: Path) -> None:
    outcomes = [json.loads(p.read_text()) for p in sorted(smoke.glob("runs/*/*/*/outcome.json"))]
    assert len(outcomes) == 4 and all(o["status"] == "ok" for o in outcomes)
    for o in outcomes:
        assert o["frames_processed"] == 15 and o["partial"] is False
        # a working VO stays well under a metre over 15 frames of KITTI 06 (measured: 0.06 m)
        assert o["ate"]["rmse"] < 0.5
        assert (o["worker"]["threads"], o["worker"]["cv2_threads"]) == (1, 1)
    for path in smoke.glob("runs/*/*/*/run.json"):  # --jobs 2: each run on its worker's thread
        config = json.loads(path.read_text())["config"]
        assert config["features"]["frontend_thread"] is False
        assert config["backend"]["helper_process"] is False


def test_smoke_report_agrees_with_the_run_files(smoke: Path) -> None:
    with open(smoke / "summary.csv") as fh:
        rows = {r["filter"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"none", "ggcm:classes=1"}
    for label, row in rows.items():
        folder = label.replace(":", "_")
        runs = [json.loads(p.read_text()) for p in smoke.glob(f"runs/KITTI_06/{folder}/*/run.json")]
        assert len(runs) == 2
        assert float(row["rmse_median"]) == pytest.approx(np.median([r["ate"]["rmse"]
                                                                     for r in runs]))
        assert float(row["posed_median"]) == np.median([r["frames_posed"] for r in runs])
        assert float(row["fps_median"]) == pytest.approx(np.median([r["fps"] for r in runs]))
    report = (smoke / "report.md").read_text()
    assert "## KITTI/06" in report and "| RMSE median |" in report and "Wilcoxon" in report
    assert f"| none | 2/0 | {float(rows['none']['rmse_median']):.3f} |" in report
    for kind in ("trajectories", "error", "rmse_box"):
        assert (smoke / f"KITTI_06_{kind}.png").stat().st_size > 5000


def test_smoke_resume_runs_nothing(smoke: Path, shared_data: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in smoke.glob("runs/*/*/*/outcome.json")}
    assert main(["ablate", "--preset", "smoke", "--data-root", str(shared_data),
                 "--out", str(smoke), "--no-progress"]) == 0
    assert {p: p.stat().st_mtime_ns for p in smoke.glob("runs/*/*/*/outcome.json")} == before
