"""An ablation: every (sequence, filter, seed) run, resumable, then the report.

The ablation folder::

    DIR/ablation.json                         the plan (and the settings a resume must keep)
    DIR/runs/<seq>/<filter>/runNN/            one :func:`pyvslam.run` results folder per run
        run.json, trajectory.tum, ...         written by the run
        ate_series.npz                        per-pose errors and aligned positions (for plots)
        outcome.json                          written last: "ok" or "failed" with the error
    DIR/report.md, DIR/*.csv, DIR/*.png       the report

A run counts as finished once its ``outcome.json`` exists, and ``outcome.json`` is written (atomically)
only after the run's own files. So an ablation killed at any moment resumes by running again
exactly the runs without one: no finished run is repeated, none is lost. A failed run is
recorded with its error and the others carry on; ``retry_failed`` runs the failed ones again.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import io
from ..errors import ConfigError, OutputError
from .executors import ONE_THREAD_CONFIG, ONE_THREAD_FILTER_ARGS, execute, limit_threads
from .plan import Job, Plan

log = logging.getLogger(__name__)

PLAN_FILE = "ablation.json"
OUTCOME_FILE = "outcome.json"
SERIES_FILE = "ate_series.npz"
RunFn = Callable[..., Any]


def job_payload(job: Job, plan: Plan, root: Path) -> dict[str, Any]:
    """What a worker needs to do one run: plain values only, so it pickles anywhere."""
    return {
        "sequence": job.sequence, "filter": job.filter.name, "filter_args": job.filter.args_dict,
        "label": job.filter.label, "run": job.run, "seed": job.seed,
        "out": str((root / job.folder).resolve()), "folder": job.folder,
        "data_root": plan.data_root, "max_frames": plan.max_frames, "config": dict(plan.config),
    }


def _default_run(seq: str, **kwargs: Any) -> Any:
    from ..api import run

    return run(seq, **kwargs)


def execute_job(payload: dict[str, Any], run_fn: RunFn | None = None) -> dict[str, Any]:
    """One run: call ``run_fn`` (default :func:`pyvslam.run`), summarise its ``run.json``.

    A payload with ``"threads": 1`` (a worker process or a Ray task) runs on one thread: the
    settings of :data:`~pyvslam.ablation.executors.ONE_THREAD_CONFIG` win over the plan's.

    Returns:
        The outcome: ``{"status": "ok", ...}`` with the run's figures, or ``{"status":
        "failed", "error": ...}``, and ``"worker"``: the thread settings the run had (None for
        a run in the ablation's own process). Any Exception of the run is a failed outcome; a
        KeyboardInterrupt propagates (the run is then repeated on resume).
    """
    run_fn = run_fn or _default_run
    out = Path(payload["out"])
    started = time.time()
    (out / SERIES_FILE).unlink(missing_ok=True)  # left by an interrupted earlier attempt
    config, filter_args, worker = _worker_settings(payload)
    try:
        result = run_fn(
            payload["sequence"], data_root=payload["data_root"], filter=payload["filter"],
            filter_args=filter_args or None, config=config or None,
            seed=payload["seed"], out=out, overwrite=True, max_frames=payload["max_frames"],
            progress=False,
        )
        _write_series(out / SERIES_FILE, getattr(result, "ate", None))
        outcome = _outcome_from_run_json(out / "run.json")
    except Exception as exc:  # the run failed: record it, carry on with the others
        log.warning("run failed: %s [%s] seed %d: %s", payload["sequence"], payload["label"],
                    payload["seed"], exc)
        outcome = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    outcome.update(sequence=payload["sequence"], filter=payload["label"], run=payload["run"],
                   seed=payload["seed"], wall_seconds=round(time.time() - started, 3),
                   worker=worker)
    return outcome


#: Filter arguments every ablation run gets: the YOLO filter scores its drops keypoint by
#: keypoint against the direct GGCM-E classes (its drops are the same with or without).
SCORED_FILTER_ARGS = {"yolo": {"score": "1"}}


def _worker_settings(payload: dict[str, Any]
                     ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any] | None]:
    """The run's config overrides and filter arguments, and its thread settings (or None)."""
    config, filter_args = dict(payload["config"] or {}), dict(payload["filter_args"] or {})
    for key, value in SCORED_FILTER_ARGS.get(payload["filter"], {}).items():
        filter_args.setdefault(key, value)
    threads = payload.get("threads")
    if threads is None:
        return config, filter_args, None
    config.update(ONE_THREAD_CONFIG)
    filter_args.update(ONE_THREAD_FILTER_ARGS.get(payload["filter"], {}))
    worker = {"threads": threads, **limit_threads(threads), "config": dict(ONE_THREAD_CONFIG),
              "filter_args": ONE_THREAD_FILTER_ARGS.get(payload["filter"], {})}
    return config, filter_args, worker


def _write_series(path: Path, ate: Any) -> None:
    """Per-pose ATE arrays of a run (not in run.json), for the error-over-time plots."""
    if ate is None:
        return
    with io.atomic_write(path, "wb") as handle:
        np.savez(handle, timestamps=np.asarray(ate.timestamps, np.float64),
                 errors=np.asarray(ate.errors, np.float64),
                 est_aligned=np.asarray(ate.est_aligned, np.float64),
                 gt_positions=np.asarray(ate.gt_positions, np.float64))


def _outcome_from_run_json(path: Path) -> dict[str, Any]:
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise OutputError(f"{path}: the run wrote no readable run.json ({exc})") from None
    keys = ("partial", "frames_total", "frames_processed", "frames_posed", "fps", "seconds",
            "counts", "ate")
    return {"status": "ok", "error": None, **{k: record.get(k) for k in keys},
            "keypoints": keypoint_score(record.get("frames") or [])}


def keypoint_score(frames: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The filter's keypoint-level counts (tp, fp, fn, tn) summed over a run's frames, with
    precision and recall; None when the filter did not score its drops (``yolo`` does)."""
    per_frame = [(f.get("filter_stats") or {}).get("keypoints") for f in frames]
    per_frame = [k for k in per_frame if k]
    if not per_frame:
        return None
    total = {k: sum(int(f[k]) for f in per_frame) for k in ("tp", "fp", "fn", "tn")}
    dropped, targets = total["tp"] + total["fp"], total["tp"] + total["fn"]
    total["precision"] = round(total["tp"] / dropped, 4) if dropped else None
    total["recall"] = round(total["tp"] / targets, 4) if targets else None
    return total


def load_outcome(root: Path, job: Job) -> dict[str, Any] | None:
    """The recorded outcome of ``job`` under the ablation folder ``root``, or None."""
    path = root / job.folder / OUTCOME_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except ValueError:
        log.warning("%s is unreadable; the run will be repeated", path)
        return None


def check_inputs(plan: Plan) -> None:
    """Every sequence, filter and setting of ``plan``, checked as :func:`pyvslam.run` would.

    Done once before the first run: a misspelt ``--seq``, a filter argument or a ``--set`` it
    refuses would otherwise fail every run it is in, one after the other, minutes apart.

    Raises:
        PyVslamError: the first input that a run would refuse (the message names it).
    """
    from ..config import check_camera_fits, check_seed, resolve
    from ..datasets import open_sequence
    from ..filters import make_filter

    config = resolve(plan.config or None)
    check_seed(plan.base_seed)
    check_seed(plan.base_seed + plan.runs - 1)
    for name in plan.sequences:
        sequence = open_sequence(name, data_root=plan.data_root)
        sequence.check_setup()
        check_camera_fits(sequence.camera, config)
    for spec in plan.filters:
        make_filter(spec.name, spec.args_dict)


def _check_plan(root: Path, plan: Plan, write: bool = True) -> None:
    """Refuse to resume with settings that change the numbers; record the plan otherwise."""
    path = root / PLAN_FILE
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError as exc:
            raise ConfigError(f"{path} is not valid JSON ({exc}); remove it or use another --out")
        fixed = plan.fixed_settings()
        changed = sorted(k for k, v in fixed.items() if io.to_jsonable(v) != old.get(k))
        if changed:
            raise ConfigError(
                f"{path} was made with other {', '.join(changed)} "
                f"({', '.join(f'{k}={old.get(k)!r}' for k in changed)}); resume with the same "
                "settings or choose another --out"
            )
    if write:
        io.write_json(path, plan.as_dict())


@dataclass
class AblationResult:
    """What an ablation produced.

    Attributes:
        out_dir: the ablation folder.
        outcomes: one outcome dict per job of the plan, in plan order (None: never ran).
        ran: how many runs this call executed (the rest were finished before).
        report: the path of ``report.md``, or None when no report was written.
    """

    out_dir: Path
    outcomes: list[dict[str, Any] | None]
    ran: int
    report: Path | None

    @property
    def n_ok(self) -> int:
        return sum(1 for o in self.outcomes if o and o["status"] == "ok")

    @property
    def n_failed(self) -> int:
        return sum(1 for o in self.outcomes if o and o["status"] == "failed")

    def summary(self) -> str:
        return (f"{len(self.outcomes)} runs: {self.n_ok} ok, {self.n_failed} failed "
                f"({self.ran} run now); report: {self.report}")


def ablate(
    plan: Plan,
    out: str | Path,
    *,
    jobs: int = 1,
    executor: str = "process",
    address: str | None = None,
    retry_failed: bool = False,
    run_nothing: bool = False,
    report: bool = True,
    progress: bool = False,
    run_fn: RunFn | None = None,
) -> AblationResult:
    """Run every job of ``plan`` not finished yet under ``out``, then write the report.

    Args:
        plan: what to run.
        out: the ablation folder (created if missing; an existing one is resumed).
        jobs: runs at the same time (worker processes, or Ray CPUs for a local Ray).
        executor: ``process``, ``serial`` or ``ray``.
        address: a Ray cluster address (``ray`` only; None starts a local instance).
        retry_failed: run again the runs recorded as failed.
        run_nothing: run no job, only (re)write the report from what is recorded.
        report: write ``report.md``, the CSV tables and the plots at the end.
        progress: show a progress bar over all runs.
        run_fn: replaces :func:`pyvslam.run` (tests); must be picklable for worker processes.
            The inputs are checked before the first run (:func:`check_inputs`) only for
            :func:`pyvslam.run`, whose checks they are.
    Returns:
        An :class:`AblationResult`; ``n_failed`` counts the runs that failed.
    """
    from ..results import claim

    root = Path(out)
    if run_nothing and not (root / PLAN_FILE).exists():
        raise ConfigError(f"{root} holds no ablation ({PLAN_FILE} not found); nothing to report")
    if not run_nothing and run_fn is None:
        check_inputs(plan)
    # One ablation runs in a folder at a time; a report-only call only reads the runs (and
    # writes its files atomically), so it may look at an ablation still going.
    folder = None if run_nothing else claim(root)
    try:
        _check_plan(root, plan, write=not run_nothing)
        all_jobs = plan.jobs()
        outcomes = [load_outcome(root, job) for job in all_jobs]
        todo = [i for i, o in enumerate(outcomes) if not run_nothing and (
            o is None or (retry_failed and o.get("status") == "failed"))]
        log.info("ablation %s: %d runs, %d finished before, %d to run", root, len(all_jobs),
                 len(all_jobs) - len(todo), len(todo))
        _run_pending(root, plan, all_jobs, outcomes, todo, jobs=jobs, executor=executor,
                     address=address, progress=progress, run_fn=run_fn)
        path = None
        if report:
            from .report import write_report

            path = write_report(root, plan, outcomes)
        return AblationResult(out_dir=root, outcomes=outcomes, ran=len(todo), report=path)
    finally:
        if folder is not None:
            folder.release()


def _run_pending(root: Path, plan: Plan, all_jobs: list[Job],
                 outcomes: list[dict[str, Any] | None], todo: list[int], *, jobs: int,
                 executor: str, address: str | None, progress: bool,
                 run_fn: RunFn | None) -> None:
    """Execute the jobs at ``todo``; each outcome is saved the moment its run ends."""
    from tqdm import tqdm

    from ..api import _sigterm_as_interrupt

    payloads = [job_payload(all_jobs[i], plan, root) for i in todo]
    index_of = {p["folder"]: i for p, i in zip(payloads, todo)}
    fn = functools.partial(execute_job, run_fn=run_fn)
    bar = tqdm(total=len(all_jobs), initial=len(all_jobs) - len(todo), disable=not progress,
               unit="run", desc="ablation", dynamic_ncols=True,
               mininterval=0.1 if sys.stderr.isatty() else 1.0)  # a log file: once a second
    try:
        with _sigterm_as_interrupt():  # a SIGTERM stops the ablation the same clean way as Ctrl-C
            _drain(root, execute(payloads, fn, executor=executor, jobs=jobs, address=address),
                   outcomes, index_of, bar)
    finally:
        bar.close()


def _drain(root: Path, results: Any, outcomes: list[dict[str, Any] | None],
           index_of: dict[str, int], bar: Any) -> None:
    """Save each outcome the moment its run ends, and advance the progress bar."""
    failed = 0
    for payload, outcome in results:
        outcome.setdefault("wall_seconds", None)
        io.write_json(root / payload["folder"] / OUTCOME_FILE, outcome)
        outcomes[index_of[payload["folder"]]] = outcome
        failed += outcome["status"] == "failed"
        bar.set_postfix(failed=failed, refresh=False)
        bar.update(1)
