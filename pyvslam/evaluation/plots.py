"""Pictures of an evaluation: the aligned estimate over the ground truth, and the error over time.

matplotlib is imported inside :func:`save_plots`. Figures are built as bare
``matplotlib.figure.Figure`` objects rendered by the Agg canvas, never through pyplot, so plotting
works without a display, leaves the caller's pyplot backend and figure list alone, and
``import pyvslam`` never pays for matplotlib.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..io import atomic_write
from .ate import AteResult

logger = logging.getLogger(__name__)

AXIS_NAMES = ("x", "y", "z")


def plane_axes(positions: np.ndarray) -> tuple[int, int]:
    """The two axes along which ``positions`` (N, 3) spread most, in increasing index order.

    For KITTI (camera y points down, the car drives in x-z) this gives (0, 2): the top view.
    """
    extent = np.ptp(np.asarray(positions, dtype=np.float64).reshape(-1, 3), axis=0)
    first, second = sorted(np.argsort(extent)[::-1][:2].tolist())
    return int(first), int(second)


def gaps_as_breaks(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t, values)`` with a NaN after each gap longer than 1.5 frame steps (the median step),
    so a line plot draws no line across frames that were not posed."""
    if len(t) < 3:
        return t, values
    step = float(np.median(np.diff(t)))
    cut = np.flatnonzero(np.diff(t) > 1.5 * step) + 1
    return np.insert(t.astype(float), cut, np.nan), np.insert(values.astype(float), cut, np.nan)


def save_plots(result: AteResult, out_dir: str | os.PathLike, title: str = "") -> list[Path]:
    """Write ``trajectory.png`` and ``ate_over_time.png`` into ``out_dir``.

    Args:
        result: an evaluation from :func:`pyvslam.evaluation.evaluate`.
        out_dir: folder to write into (created if missing).
        title: prefix of both figure titles (e.g. the sequence and filter name).

    Returns:
        The paths written, in the order above.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create plot folder {out_dir}: {exc.strerror or exc}") from exc
    paths = [out_dir / "trajectory.png", out_dir / "ate_over_time.png"]
    for path, draw in zip(paths, (_draw_trajectory, _draw_errors), strict=True):
        fig = draw(Figure, result, title)
        FigureCanvasAgg(fig)
        with atomic_write(path, "wb") as handle:
            fig.savefig(handle, format="png", dpi=120)
        logger.info("wrote %s", path)
    return paths


def _draw_trajectory(figure_class, result: AteResult, title: str):
    """Top view of ground truth and aligned estimate on the two widest axes."""
    a, b = plane_axes(result.gt_positions)
    fig = figure_class(figsize=(6.4, 5.6))
    ax = fig.add_subplot()
    ax.plot(
        result.gt_positions[:, a], result.gt_positions[:, b], "-", color="0.3", label="ground truth"
    )
    ax.plot(
        result.est_aligned[:, a],
        result.est_aligned[:, b],
        "-",
        color="tab:blue",
        label=f"estimate ({result.align}-aligned)",
    )
    ax.plot(result.gt_positions[0, a], result.gt_positions[0, b], "o", color="0.3", label="start")
    ax.set_xlabel(f"{AXIS_NAMES[a]} (m)")
    ax.set_ylabel(f"{AXIS_NAMES[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(
        f"{title + ': ' if title else ''}ATE RMSE {result.rmse:.3f} m, {result.n_matched} poses"
    )
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def _draw_errors(figure_class, result: AteResult, title: str):
    """Translation error of each matched pose against time since the first match."""
    t, errors = gaps_as_breaks(result.timestamps - result.timestamps[0], result.errors)
    fig = figure_class(figsize=(6.4, 3.6))
    ax = fig.add_subplot()
    ax.plot(t, errors, "-", color="tab:red", label="translation error")
    ax.axhline(
        result.rmse, color="k", linestyle="--", linewidth=1, label=f"RMSE {result.rmse:.3f} m"
    )
    ax.set_xlabel("time since first matched pose (s)")
    ax.set_ylabel("ATE (m)")
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{title + ': ' if title else ''}position error over time")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig
