"""``--executor ray`` on a local Ray instance (skipped where the ``distributed`` extra is absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pyvslam.ablation import Plan, ablate, parse_filters
from pyvslam.ablation.executors import execute
from pyvslam.errors import ConfigError
from tests.test_ablation_fake import fake_run

REPO = Path(__file__).resolve().parents[1]


def test_ray_missing_or_misused_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--executor ray only"):
        list(execute([], lambda p: p, executor="process", address="auto"))
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match=r"pyvslam\[distributed\]"):
            list(execute([{}], lambda p: p, executor="ray"))


def test_ray_local_instance_runs_and_records(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                             ) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'pyvslam[distributed]')")
    # Ray's workers import the fake run function by module name: they need the repository.
    monkeypatch.setenv("PYTHONPATH", f"{REPO}:{os.environ.get('PYTHONPATH', '')}")
    plan = Plan(sequences=("KITTI/06",), filters=tuple(parse_filters("none,ggcm,yolo")), runs=2)
    result = ablate(plan, tmp_path, executor="ray", jobs=2, run_fn=fake_run)
    status = {(j.filter.name, j.run): o["status"] for j, o in zip(plan.jobs(), result.outcomes)}
    assert sorted(status.values()).count("ok") == 4
    assert status[("yolo", 0)] == status[("yolo", 1)] == "failed"
    assert (tmp_path / "report.md").exists()
    again = ablate(plan, tmp_path, executor="ray", jobs=2, run_fn=fake_run, report=False)
    assert again.ran == 0 and again.n_ok == 4
