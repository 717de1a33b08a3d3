"""Figures of an ablation, one set per sequence.

- ``<seq>_trajectories.png``: each filter's median run (the run whose RMSE is nearest the
  median), Sim(3)-aligned, over the ground truth, in the plane of largest motion.
- ``<seq>_error.png``: those runs' position error over time (the paper's Figure 8).
- ``<seq>_rmse_box.png``: a box plot of per-run RMSE per filter, every run drawn as a dot.

matplotlib is imported only here, with the Agg canvas (no display needed).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from .. import io
from .plan import Plan

log = logging.getLogger(__name__)


def median_run(outcomes: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The successful outcome whose RMSE is nearest the median (ties: the lowest seed)."""
    runs = [o for o in outcomes if o.get("status") == "ok" and o.get("ate")]
    if not runs:
        return None
    med = float(np.median([o["ate"]["rmse"] for o in runs]))
    return min(runs, key=lambda o: (abs(o["ate"]["rmse"] - med), o["seed"]))


def load_series(root: Path, folder: str) -> dict[str, np.ndarray] | None:
    """A run's ``ate_series.npz`` (timestamps, errors, est_aligned, gt_positions) or None."""
    path = root / folder / "ate_series.npz"
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError):
        return None


def _save(fig: Any, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with io.atomic_write(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)
    log.info("wrote %s", path)


def _draw_trajectories(series: dict[str, dict[str, np.ndarray]], title: str) -> Any:
    from matplotlib.figure import Figure

    from ..evaluation.plots import AXIS_NAMES, plane_axes

    # The ground truth of the run with the most matched poses covers the others' spans.
    gt = max(series.values(), key=lambda s: len(s["gt_positions"]))["gt_positions"]
    a, b = plane_axes(gt)
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot()
    ax.plot(gt[:, a], gt[:, b], color="black", lw=2.0, ls="--", label="ground truth")
    for label, s in series.items():
        ax.plot(s["est_aligned"][:, a], s["est_aligned"][:, b], lw=1.2, label=label)
    ax.set_xlabel(f"{AXIS_NAMES[a]} [m]")
    ax.set_ylabel(f"{AXIS_NAMES[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{title}: median run per filter (Sim(3)-aligned)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _draw_errors(series: dict[str, dict[str, np.ndarray]], title: str) -> Any:
    from matplotlib.figure import Figure

    t0 = min(float(s["timestamps"][0]) for s in series.values() if len(s["timestamps"]))
    fig = Figure(figsize=(7.0, 3.8))
    ax = fig.add_subplot()
    for label, s in series.items():
        ax.plot(s["timestamps"] - t0, s["errors"], lw=1.2, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"{title}: ATE over time, median run per filter")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _draw_box(rmses: dict[str, list[float]], title: str) -> Any:
    from matplotlib.figure import Figure

    labels = list(rmses)
    fig = Figure(figsize=(1.6 + 1.1 * len(labels), 4.0))
    ax = fig.add_subplot()
    ax.boxplot([rmses[k] for k in labels], showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20, fontsize=8)
    rng = np.random.default_rng(0)  # fixed jitter: the same report gives the same picture
    for i, label in enumerate(labels, start=1):
        vals = np.asarray(rmses[label])
        ax.plot(i + rng.uniform(-0.12, 0.12, len(vals)), vals, "o", ms=4, alpha=0.7)
    ax.set_ylabel("ATE RMSE per run [m]")
    ax.set_title(f"{title}: RMSE over runs")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def sequence_figures(root: Path, plan: Plan, outcomes: list[dict[str, Any] | None], seq: str,
                     stem: str) -> list[str]:
    """Draw the three figures of ``seq`` into ``root``; returns the file names written.

    A figure without anything to draw (no run with an ATE) is left out.
    """
    by_filter: dict[str, list[dict[str, Any]]] = {f.label: [] for f in plan.filters}
    for job, o in zip(plan.jobs(), outcomes):
        if job.sequence == seq and o is not None:
            by_filter[job.filter.label].append({**o, "folder": job.folder})
    series: dict[str, dict[str, np.ndarray]] = {}
    for label, runs in by_filter.items():
        best = median_run(runs)
        data = load_series(root, best["folder"]) if best else None
        if data is not None and len(data["errors"]):
            series[label] = data
    rmses = {label: [o["ate"]["rmse"] for o in runs if o.get("status") == "ok" and o.get("ate")]
             for label, runs in by_filter.items()}
    rmses = {k: v for k, v in rmses.items() if v}
    written = []
    jobs = [(f"{stem}_trajectories.png", _draw_trajectories, series),
            (f"{stem}_error.png", _draw_errors, series),
            (f"{stem}_rmse_box.png", _draw_box, rmses)]
    for name, draw, data in jobs:
        if data:
            _save(draw(data, seq), root / name)
            written.append(name)
    return written
