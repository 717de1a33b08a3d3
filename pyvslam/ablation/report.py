"""The report of an ablation: ``report.md``, CSV tables and plots, from the recorded outcomes.

Tables follow the paper's (Tables 3-4: ATE RMSE, std, max, min; Tables 5-6: change against the
unfiltered system), with two differences that make them honest: each figure is the *median over
runs* with its spread, and a paired test says whether a difference is more than seed noise.
Everything is computed from the ``outcome.json`` files, which copy each run's ``run.json``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import io
from .plan import Plan, safe_name
from .stats import Paired, Spread, change_percent, paired_test, spread

log = logging.getLogger(__name__)

BASELINE = "none"
ATE_KEYS = ("rmse", "std", "max", "min")


@dataclass(frozen=True)
class Cell:
    """Figures of one (sequence, filter) over its runs.

    Attributes:
        sequence, filter: what was run (``filter`` is the label).
        n_runs, n_ok, n_failed, n_no_ate: runs planned, succeeded, failed, succeeded without ATE.
        ate: ATE figure name -> its spread over runs (metres, Sim(3)-aligned).
        lost, reinit, posed, fps: spread over runs of LOST frames, reinitializations,
            frames posed and frames/s.
        segments: spread over runs of the map segments evaluated (a run that started new maps
            is aligned per map, its RMSE pooled over them; see ``evaluation.segments``).
        rmse_by_seed: seed -> RMSE, the runs that enter the paired test.
    """

    sequence: str
    filter: str
    n_runs: int
    n_ok: int
    n_failed: int
    n_no_ate: int
    ate: dict[str, Spread]
    lost: Spread
    reinit: Spread
    posed: Spread
    fps: Spread
    rmse_by_seed: dict[int, float]
    segments: Spread


def make_cell(sequence: str, label: str, outcomes: list[dict[str, Any] | None]) -> Cell:
    """Summarise the outcomes of one (sequence, filter); ``None`` entries never ran."""
    ok = [o for o in outcomes if o and o.get("status") == "ok"]
    with_ate = [o for o in ok if o.get("ate")]
    counts = [o.get("counts") or {} for o in ok]
    return Cell(
        sequence=sequence, filter=label, n_runs=len(outcomes), n_ok=len(ok),
        n_failed=sum(1 for o in outcomes if o and o.get("status") == "failed"),
        n_no_ate=len(ok) - len(with_ate),
        ate={k: spread([o["ate"][k] for o in with_ate]) for k in ATE_KEYS},
        lost=spread([c.get("LOST", 0) for c in counts]),
        reinit=spread([c.get("reinitializations", 0) for c in counts]),
        posed=spread([o.get("frames_posed") for o in ok]),
        fps=spread([o.get("fps") for o in ok]),
        rmse_by_seed={int(o["seed"]): float(o["ate"]["rmse"]) for o in with_ate},
        segments=spread([n_segments(o["ate"]) for o in with_ate]),
    )


def n_segments(ate: dict[str, Any]) -> int:
    """Map segments an ``ate`` record was evaluated in (1 for a record without the key)."""
    return int(ate.get("n_segments", 1))


def build_cells(plan: Plan, outcomes: list[dict[str, Any] | None]) -> list[Cell]:
    """One :class:`Cell` per (sequence, filter) of ``plan``, in plan order."""
    groups: dict[tuple[str, str], list[dict[str, Any] | None]] = {}
    for job, outcome in zip(plan.jobs(), outcomes):
        groups.setdefault((job.sequence, job.filter.label), []).append(outcome)
    return [make_cell(seq, f.label, groups[(seq, f.label)])
            for seq in plan.sequences for f in plan.filters]


def _fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _range(s: Spread, digits: int = 3) -> str:
    return "n/a" if s.n == 0 else f"{_fmt(s.lo, digits)}-{_fmt(s.hi, digits)}"


def _baseline(cells: list[Cell], sequence: str) -> Cell | None:
    return next((c for c in cells if c.sequence == sequence and c.filter == BASELINE), None)


def summary_rows(cells: list[Cell]) -> list[dict[str, Any]]:
    """The rows of ``summary.csv`` (plain numbers; NaN where unknown)."""
    rows = []
    for c in cells:
        base = _baseline(cells, c.sequence)
        row: dict[str, Any] = {"sequence": c.sequence, "filter": c.filter, "runs": c.n_runs,
                               "ok": c.n_ok, "failed": c.n_failed, "no_ate": c.n_no_ate}
        for key, s in c.ate.items():
            row[f"{key}_median"] = s.median
        row.update(rmse_q1=c.ate["rmse"].q1, rmse_q3=c.ate["rmse"].q3,
                   rmse_lo=c.ate["rmse"].lo, rmse_hi=c.ate["rmse"].hi,
                   change_pct=change_percent(base.ate["rmse"].median, c.ate["rmse"].median)
                   if base else math.nan,
                   lost_median=c.lost.median, reinit_median=c.reinit.median,
                   segments_median=c.segments.median,
                   posed_median=c.posed.median, fps_median=c.fps.median)
        rows.append(row)
    return rows


def paired_rows(cells: list[Cell]) -> list[tuple[Cell, Paired]]:
    """Each non-baseline cell with its paired test against ``none`` of the same sequence."""
    out = []
    for c in cells:
        base = _baseline(cells, c.sequence)
        if base is not None and c.filter != BASELINE:
            out.append((c, paired_test(base.rmse_by_seed, c.rmse_by_seed)))
    return out


def _ate_table(cells: list[Cell], rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        ("| filter | runs ok/failed | RMSE median | RMSE IQR | RMSE range | std | max | min "
         "| change vs none | frames posed | LOST frames | reinit. | segments | frames/s |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, row in zip(cells, rows):
        r = c.ate["rmse"]
        iqr = "n/a" if r.n == 0 else f"{_fmt(r.q1)}-{_fmt(r.q3)}"
        change = row["change_pct"]
        change_txt = "-" if c.filter == BASELINE else (
            "n/a" if not math.isfinite(change) else f"{change:+.2f} %")
        lines.append(
            f"| {c.filter} | {c.n_ok}/{c.n_failed} | {_fmt(r.median)} | {iqr} | {_range(r)} "
            f"| {_fmt(c.ate['std'].median)} | {_fmt(c.ate['max'].median)} "
            f"| {_fmt(c.ate['min'].median)} | {change_txt} | {_fmt(c.posed.median, 0)} "
            f"| {_fmt(c.lost.median, 0)} | {_fmt(c.reinit.median, 0)} "
            f"| {_range(c.segments, 0)} | {_fmt(c.fps.median, 2)} |"
        )
    return lines


def _paired_table(pairs: list[tuple[Cell, Paired]]) -> list[str]:
    lines = ["| filter | pairs | differing | median diff (filter - none) | filter lower in "
             "| Wilcoxon p | what it shows |", "|---|---|---|---|---|---|---|"]
    for c, p in pairs:
        lines.append(f"| {c.filter} | {p.n_pairs} | {p.n_nonzero} | {_fmt(p.median_diff, 4)} "
                     f"| {p.n_better}/{p.n_pairs} | {_fmt(p.p_value, 4)} | {p.note} |")
    return lines


def _notes(cells: list[Cell]) -> list[str]:
    notes = []
    for c in cells:
        if c.ate["rmse"].identical:
            notes.append(f"- {c.sequence} [{c.filter}]: all {c.ate['rmse'].n} runs gave the "
                         "same RMSE: the seed does not change this configuration's result.")
        if c.segments.n and c.segments.hi > 1:
            notes.append(f"- {c.sequence} [{c.filter}]: runs started new maps ({_range(c.segments, 0)} "
                         "segments): each map segment is aligned with its own Sim(3) and the "
                         "RMSE pooled over all segments' errors.")
        if c.n_no_ate:
            notes.append(f"- {c.sequence} [{c.filter}]: {c.n_no_ate} successful run(s) have no "
                         "ATE (no ground truth, or fewer than 3 posed frames).")
    return notes


def _threads(outcomes: list[dict[str, Any] | None]) -> list[str]:
    """How many threads the runs had, from what each run's worker recorded."""
    kinds: dict[str, int] = {}
    for o in outcomes:
        if o is None or "worker" not in o:  # not run, or its worker died before reporting
            continue
        w = o["worker"]
        if w:
            env = ", ".join(f"{k}={v}" for k, v in w.items() if k.endswith("_NUM_THREADS"))
            settings = ", ".join(f"{k}={v}" for k, v in {**w["config"], **w["filter_args"]}.items())
            kind = (f"in a worker of {w['threads']} thread(s): {settings}; OpenCV "
                    f"{w['cv2_threads']} thread(s), numba {w['numba_threads']}; {env}")
        else:
            kind = "in the ablation's own process, with the threads its configuration gives"
        kinds[kind] = kinds.get(kind, 0) + 1
    return [f"- {n} run(s) {kind}." for kind, n in kinds.items()]


def _failures(plan: Plan, outcomes: list[dict[str, Any] | None]) -> list[str]:
    lines = []
    for job, o in zip(plan.jobs(), outcomes):
        if o is None:
            lines.append(f"| {job.sequence} | {job.filter.label} | {job.run} | {job.seed} "
                         "| not run yet |")
        elif o.get("status") == "failed":
            error = str(o.get("error", "")).replace("|", "/").replace("\n", " ")[:300]
            lines.append(f"| {job.sequence} | {job.filter.label} | {job.run} | {job.seed} "
                         f"| {error} |")
    if not lines:
        return []
    return ["## Runs that failed or did not run", "", "| sequence | filter | run | seed | error |",
            "|---|---|---|---|---|", *lines, ""]


def render_markdown(plan: Plan, outcomes: list[dict[str, Any] | None], cells: list[Cell],
                    figures: dict[str, list[str]]) -> str:
    """The text of ``report.md``."""
    rows, pairs = summary_rows(cells), paired_rows(cells)
    done = sum(1 for o in outcomes if o is not None)
    lines = [
        "# Ablation report", "",
        f"Generated {_dt.datetime.now().isoformat(timespec='seconds')} from {done} of "
        f"{len(outcomes)} runs: {len(plan.sequences)} sequence(s) x {len(plan.filters)} "
        f"filter(s) x {plan.runs} run(s), seeds {plan.base_seed}..{plan.base_seed + plan.runs - 1} "
        f"(the same seeds for every filter), max frames {plan.max_frames or 'all'}.", "",
        "ATE after Sim(3) alignment, in the ground truth's units (metres). Each figure is the "
        "median over runs; `std`, `max`, `min` are a run's own error statistics (the paper's "
        "Tables 3-4), medianed over runs. `change vs none` is (filter - none) / none of the "
        "median RMSE, negative = lower error (the paper's Tables 5-6). An ATE is computed over "
        "the frames a run posed only: compare `frames posed` before trusting a lower RMSE.", "",
    ]
    for seq in plan.sequences:
        seq_cells = [c for c in cells if c.sequence == seq]
        seq_rows = [r for r in rows if r["sequence"] == seq]
        lines += [f"## {seq}", "", *_ate_table(seq_cells, seq_rows), ""]
        seq_pairs = [(c, p) for c, p in pairs if c.sequence == seq]
        if seq_pairs:
            lines += ["Paired by seed against `none` (two-sided Wilcoxon signed-rank on the "
                      "per-run RMSE; pairs with equal RMSE are dropped):", "",
                      *_paired_table(seq_pairs), ""]
        lines += _keypoint_lines(plan, outcomes, seq)
        lines += [f"![{name}]({name})" for name in figures.get(seq, [])] + [""]
    notes = _notes(cells) + _threads(outcomes)
    if notes:
        lines += ["## Notes", "", *notes, ""]
    lines += _failures(plan, outcomes)
    lines += ["Files: `summary.csv` (this table), `paired.csv` (the tests), `runs.csv` (every run)."]
    return "\n".join(lines) + "\n"


def _keypoint_lines(plan: Plan, outcomes: list[dict[str, Any] | None], seq: str) -> list[str]:
    """What a scoring filter (``yolo``) dropped against the direct GGCM-E classes, per run."""
    found: dict[str, list[dict[str, Any]]] = {}
    for job, o in zip(plan.jobs(), outcomes):
        if job.sequence == seq and o and o.get("keypoints"):
            found.setdefault(job.filter.label, []).append(o["keypoints"])
    def median_pct(scores: list[dict[str, Any]], key: str) -> str:
        vals = [s[key] for s in scores if s.get(key) is not None]
        return f"{100 * float(np.median(vals)):.1f} %" if vals else "-"

    lines = []
    for label, scores in found.items():
        lines.append(f"- `{label}`: keypoint-level precision {median_pct(scores, 'precision')}, "
                     f"recall {median_pct(scores, 'recall')} against the direct GGCM-E classes "
                     f"of the dropped class (median of {len(scores)} runs; each run's in "
                     "`runs.csv`).")
    return lines + [""] if lines else []


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with io.atomic_write(path) as handle:
        if not rows:
            return
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def run_rows(plan: Plan, outcomes: list[dict[str, Any] | None]) -> list[dict[str, Any]]:
    """The rows of ``runs.csv``: one per job, its status and figures."""
    rows = []
    for job, o in zip(plan.jobs(), outcomes):
        o = o or {}
        ate = o.get("ate") or {}
        counts = o.get("counts") or {}
        rows.append({
            "sequence": job.sequence, "filter": job.filter.label, "run": job.run,
            "seed": job.seed, "status": o.get("status", "pending"),
            **{k: ate.get(k, "") for k in ATE_KEYS},
            "frames_processed": o.get("frames_processed", ""),
            "frames_posed": o.get("frames_posed", ""), "lost": counts.get("LOST", ""),
            "reinitializations": counts.get("reinitializations", ""),
            "segments": n_segments(ate) if ate else "",
            "kp_precision": (o.get("keypoints") or {}).get("precision", ""),
            "kp_recall": (o.get("keypoints") or {}).get("recall", ""),
            "fps": o.get("fps", ""), "folder": job.folder, "error": o.get("error") or "",
        })
    return rows


def write_report(root: str | Path, plan: Plan, outcomes: list[dict[str, Any] | None],
                 plots: bool = True) -> Path:
    """Write ``report.md``, ``summary.csv``, ``paired.csv``, ``runs.csv`` and the plots.

    Args:
        root: the ablation folder.
        plan: the plan the outcomes belong to.
        outcomes: one per ``plan.jobs()`` entry (None: not run).
        plots: draw the figures (matplotlib).
    Returns:
        The path of ``report.md``.
    """
    root = Path(root)
    cells = build_cells(plan, outcomes)
    figures: dict[str, list[str]] = {}
    if plots:
        from .plots import sequence_figures

        for seq in plan.sequences:
            figures[seq] = sequence_figures(root, plan, outcomes, seq, safe_name(seq))
    _write_csv(root / "summary.csv", summary_rows(cells))
    _write_csv(root / "paired.csv", [
        {"sequence": c.sequence, "filter": c.filter, "pairs": p.n_pairs,
         "differing": p.n_nonzero, "median_diff": p.median_diff, "filter_lower": p.n_better,
         "p_value": p.p_value, "note": p.note} for c, p in paired_rows(cells)])
    _write_csv(root / "runs.csv", run_rows(plan, outcomes))
    path = root / "report.md"
    with io.atomic_write(path) as handle:
        handle.write(render_markdown(plan, outcomes, cells, figures))
    log.info("wrote %s", path)
    return path
