"""The ablation runner with a fake run function: resume, failures, report consistency, grammar."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import cv2
import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pyvslam.ablation import FilterSpec, Plan, ablate, parse_filter, parse_filters
from pyvslam.ablation.plan import plan_from_options
from pyvslam.ablation.runner import _worker_settings
from pyvslam.errors import ConfigError
from tests.test_ablation_fake import fake_ate, fake_run


def _plan(filters: str = "none,ggcm,yolo", runs: int = 3, **kw) -> Plan:
    return Plan(sequences=("KITTI/06", "KITTI/07"), filters=tuple(parse_filters(filters)),
                runs=runs, **kw)


def _calls(root: Path) -> list[str]:
    path = root / "calls.log"
    return path.read_text().split() if path.exists() else []


# ------------------------------------------------------------------------------ filter grammar

def test_parse_filters_grammar() -> None:
    specs = parse_filters("none,ggcm,ggcm:classes=5+6;l=16,yolo:classes=all")
    assert [s.label for s in specs] == ["none", "ggcm", "ggcm:classes=5+6;l=16",
                                        "yolo:classes=all"]
    assert specs[2].args_dict == {"classes": "5,6", "l": "16"}
    assert parse_filters(["none", "ggcm:classes=6"])[1].args_dict == {"classes": "6"}


def test_parse_module_class_filters() -> None:
    plain = parse_filter("mypkg.filters:Mine")
    assert (plain.name, plain.args) == ("mypkg.filters:Mine", ())
    with_args = parse_filter("mypkg.filters:Mine:k=1;j=a+b")
    assert with_args.name == "mypkg.filters:Mine"
    assert with_args.args_dict == {"k": "1", "j": "a,b"}


@pytest.mark.parametrize("text, words", [
    ("ggcm:classes", "key=value"), ("sift", "unknown filter"), ("none,none", "more than once"),
    ("none:x=1", "takes no arguments"), ("ggcm:a=1;a=2", "given twice"), ("ggcm,", "empty"),
])
def test_parse_filters_rejects(text: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words):
        parse_filters(text)


_key = st.from_regex(r"[a-z][a-z0-9_]{0,5}", fullmatch=True)
_value = st.from_regex(r"[A-Za-z0-9_.]{1,4}(,[A-Za-z0-9_.]{1,4}){0,2}", fullmatch=True)


@given(st.sampled_from(["ggcm", "yolo", "pkg.mod:Cls"]),
       st.dictionaries(_key, _value, max_size=3))
def test_label_round_trips(name: str, args: dict[str, str]) -> None:
    spec = FilterSpec(name, tuple(args.items()))
    assert parse_filter(spec.label) == spec


def test_presets_and_overrides() -> None:
    plan = plan_from_options(preset="smoke", runs=3, sequences=["KITTI/07,TUM/fr2_desk_sparse"])
    assert plan.sequences == ("KITTI/07", "TUM/fr2_desk_sparse")
    assert plan.runs == 3 and plan.max_frames == 15
    assert [f.label for f in plan.filters] == ["none", "ggcm:classes=1"]
    assert plan_from_options(preset="smoke", max_frames=0).max_frames is None
    # every filter of one run index shares the seed: the pairing of the paired test
    seeds = {(j.sequence, j.filter.label, j.run): j.seed for j in plan.jobs()}
    assert all(seeds[(s, "none", r)] == seeds[(s, "ggcm:classes=1", r)] == r
               for s, _, r in seeds)


# ------------------------------------------------------------------------------ runs and resume

def test_failures_are_recorded_and_the_rest_carry_on(tmp_path: Path) -> None:
    plan = _plan()
    result = ablate(plan, tmp_path, executor="serial", run_fn=fake_run)
    assert (result.n_ok, result.n_failed, result.ran) == (12, 6, 18)
    for job, outcome in zip(plan.jobs(), result.outcomes):
        recorded = json.loads((tmp_path / job.folder / "outcome.json").read_text())
        assert recorded == outcome
        if job.filter.name == "yolo":
            assert outcome["status"] == "failed" and "ModelError" in outcome["error"]
    report = (tmp_path / "report.md").read_text()
    assert "## Runs that failed" in report and "ggcm_yolo.onnx not found" in report


def test_resume_after_interrupt_repeats_nothing_finished(tmp_path: Path) -> None:
    plan = _plan("none,ggcm,keep_all:interrupt=1", runs=3)
    with pytest.raises(KeyboardInterrupt):
        ablate(plan, tmp_path, executor="serial", run_fn=fake_run)
    first = _calls(tmp_path)
    # run-major order: all of run 0 and the run-1 jobs before the interrupting one finished
    assert len(first) == 6 + 3
    interrupted = first[-1]
    assert not (tmp_path / interrupted / "outcome.json").exists()
    # resume without the interrupt: only the unfinished runs go again, the interrupted one too
    resumed = Plan(sequences=plan.sequences, filters=plan.filters, runs=3)
    with pytest.raises(ConfigError):  # a different filter set is fine, other settings are not
        ablate(Plan(sequences=plan.sequences, filters=plan.filters, runs=3, max_frames=5),
               tmp_path, executor="serial", run_fn=fake_run)
    result = ablate(resumed, tmp_path, executor="serial", run_fn=lambda *a, **k: fake_run(
        *a, **{**k, "filter_args": None}))
    second = _calls(tmp_path)[len(first):]
    assert result.ran == 18 - 8 and len(second) == 10
    assert set(first[:-1]).isdisjoint(second) and interrupted in second
    assert result.n_ok == 18
    again = ablate(resumed, tmp_path, executor="serial", run_fn=fake_run)
    assert again.ran == 0 and len(_calls(tmp_path)) == len(first) + len(second)


def test_retry_failed_runs_only_the_failed(tmp_path: Path) -> None:
    plan = _plan(runs=2)
    ablate(plan, tmp_path, executor="serial", run_fn=fake_run, report=False)
    n = len(_calls(tmp_path))
    result = ablate(plan, tmp_path, executor="serial", run_fn=fake_run, retry_failed=True,
                    report=False)
    retried = _calls(tmp_path)[n:]
    assert result.ran == 4 and len(retried) == 4 and all("/yolo/" in c for c in retried)


def test_process_pool_survives_a_dying_worker(tmp_path: Path) -> None:
    plan = Plan(sequences=("KITTI/06",), filters=tuple(parse_filters("none,keep_all:crash=1")),
                runs=2)
    result = ablate(plan, tmp_path, executor="process", jobs=2, run_fn=fake_run, report=False)
    status = {(j.filter.name, j.run): o["status"] for j, o in zip(plan.jobs(), result.outcomes)}
    assert status == {("none", 0): "ok", ("none", 1): "ok",
                      ("keep_all", 0): "failed", ("keep_all", 1): "failed"}
    assert all("worker process died" in o["error"] for o in result.outcomes
               if o["status"] == "failed")


def test_each_worker_keeps_to_one_thread(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")  # this process's own: the workers get 1
    plan = Plan(sequences=("KITTI/06",), filters=tuple(parse_filters("none,ggcm")), runs=2,
                config={"features.n_features": "1500", "backend.helper_process": "true"})
    result = ablate(plan, tmp_path, executor="process", jobs=2, run_fn=fake_run)
    seen = [json.loads(p.read_text())["seen"] for p in sorted(tmp_path.glob("runs/*/*/*/run.json"))]
    assert len(seen) == 4
    for s in seen:
        # the plan's setting is kept, the two that would start threads are overridden
        assert s["config"] == {"features.n_features": "1500", "features.frontend_thread": False,
                               "backend.helper_process": False}
        assert (s["cv2_threads"], s["numba_threads"]) == (1, 1)
        assert s["env"] == dict.fromkeys(s["env"], "1") and len(s["env"]) == 4
        assert s["pid"] != os.getpid()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"
    assert all(o["worker"]["cv2_threads"] == 1 and o["worker"]["threads"] == 1
               for o in result.outcomes)
    report = (tmp_path / "report.md").read_text()
    assert ("- 4 run(s) in a worker of 1 thread(s): features.frontend_thread=False, "
            "backend.helper_process=False; OpenCV 1 thread(s), numba 1;") in report


def test_runs_in_this_process_keep_their_configuration(tmp_path: Path) -> None:
    plan = Plan(sequences=("KITTI/06",), filters=tuple(parse_filters("none")), runs=2,
                config={"features.frontend_thread": "true"})
    result = ablate(plan, tmp_path, executor="serial", run_fn=fake_run)
    seen = [json.loads(p.read_text())["seen"] for p in sorted(tmp_path.glob("runs/*/*/*/run.json"))]
    assert [s["config"] for s in seen] == [{"features.frontend_thread": "true"}] * 2
    assert [o["worker"] for o in result.outcomes] == [None, None]
    assert "- 2 run(s) in the ablation's own process" in (tmp_path / "report.md").read_text()


def test_a_one_thread_yolo_worker_gives_onnxruntime_one_thread() -> None:
    payload = {"filter": "yolo", "filter_args": {"classes": "6"}, "config": {}, "threads": 1}
    before = cv2.getNumThreads(), numba.get_num_threads()
    try:
        _, filter_args, worker = _worker_settings(payload)
    finally:  # it sets this process's thread counts; the other tests keep theirs
        cv2.setNumThreads(before[0])
        numba.set_num_threads(before[1])
    # every ablation run of the YOLO filter also scores its drops keypoint by keypoint
    assert filter_args == {"classes": "6", "score": "1", "threads": "1"}
    assert worker["filter_args"] == {"threads": "1"} and worker["numba_threads"] == 1


def test_keypoint_scores_are_summed_over_a_runs_frames() -> None:
    from pyvslam.ablation.runner import keypoint_score

    frames = [{"filter_stats": {"keypoints": {"tp": 3, "fp": 1, "fn": 6, "tn": 10}}},
              {"filter_stats": None},  # a frame the filter did not see (lost before it)
              {"filter_stats": {"keypoints": {"tp": 1, "fp": 0, "fn": 2, "tn": 7}}}]
    assert keypoint_score(frames) == {"tp": 4, "fp": 1, "fn": 8, "tn": 17,
                                      "precision": 0.8, "recall": 0.3333}
    assert keypoint_score([{"filter_stats": {"dropped": 5}}]) is None  # ggcm does not score


# ------------------------------------------------------------------------------ the report

def test_report_matches_the_run_files(tmp_path: Path) -> None:
    plan = _plan("none,ggcm", runs=5)
    ablate(plan, tmp_path, executor="serial", run_fn=fake_run)
    with open(tmp_path / "summary.csv") as fh:
        rows = {(r["sequence"], r["filter"]): r for r in csv.DictReader(fh)}
    for seq in plan.sequences:
        for label in ("none", "ggcm"):
            runs = [json.loads((tmp_path / j.folder / "run.json").read_text())["ate"]["rmse"]
                    for j in plan.jobs() if j.sequence == seq and j.filter.label == label]
            assert float(rows[(seq, label)]["rmse_median"]) == pytest.approx(np.median(runs))
        none, ggcm = (float(rows[(seq, f)]["rmse_median"]) for f in ("none", "ggcm"))
        assert float(rows[(seq, "ggcm")]["change_pct"]) == pytest.approx(
            100 * (ggcm - none) / none)
    with open(tmp_path / "paired.csv") as fh:
        paired = list(csv.DictReader(fh))
    # ggcm's fake errors are exactly 10 % lower on every seed: 5 of 5 pairs lower, p = 2/2^5
    assert [int(p["filter_lower"]) for p in paired] == [5, 5]
    assert all(float(p["p_value"]) == pytest.approx(0.0625) for p in paired)
    assert all("too few" in p["note"] for p in paired)
    expected_rmse = fake_ate("KITTI/06", "ggcm", 0).rmse
    assert f"{expected_rmse:.3f}" in (tmp_path / "runs.csv").read_text()
    report = (tmp_path / "report.md").read_text()
    for seq in ("KITTI/06", "KITTI/07"):
        assert f"## {seq}" in report
        stem = seq.replace("/", "_")
        for kind in ("trajectories", "error", "rmse_box"):
            assert f"]({stem}_{kind}.png)" in report
            assert (tmp_path / f"{stem}_{kind}.png").stat().st_size > 5000
    assert report.count("| RMSE median |") == 2


def test_report_only_runs_nothing_and_needs_an_ablation(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="holds no ablation"):
        ablate(_plan(), tmp_path, run_nothing=True, run_fn=fake_run)
    plan = _plan("none,ggcm", runs=2)
    ablate(Plan(sequences=plan.sequences, filters=plan.filters, runs=1), tmp_path,
           executor="serial", run_fn=fake_run, report=False)
    (tmp_path / ".lock").write_text("1")  # as if another ablation held the folder
    result = ablate(plan, tmp_path, run_nothing=True, run_fn=fake_run)
    assert result.ran == 0 and len(_calls(tmp_path)) == 4
    assert result.report.read_text().count("not run yet") == 4
