"""``pyvslam.run``: one odometry run over a sequence, what the command line and tests call.

The run is checked before any frame is processed (sequence, camera, filter, config, results
folder), then frames flow through :class:`~pyvslam.odometry.VisualOdometry`. Whatever happens
next (the end of the sequence, Ctrl-C, SIGTERM, an exception), the trajectory so far is written,
and ``run.json`` says ``"partial": true`` unless every frame was processed.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from . import config as cfg
from .errors import DatasetError, PyVslamError, interrupt_in_chain
from .filters import KeypointFilter, make_filter
from .types import TrackState, Trajectory

log = logging.getLogger(__name__)

# Checkpoints of every output file while a run goes, for a run killed without clean-up (SIGKILL,
# out of memory): at most one every CHECKPOINT_S seconds, and at most CHECKPOINT_SHARE of the
# run's time (run.json grows with the frames, so a checkpoint every so many frames would cost a
# long run more and more). A run that ends any other way writes its files at the end.
CHECKPOINT_S = 10.0
CHECKPOINT_SHARE = 0.05


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        sequence: the sequence's name.
        filter: the filter's name ("none" without one).
        trajectory: every posed frame (final estimates).
        keyframes: keyframe poses.
        frames: per-frame records (dicts as written to run.json).
        counts: frames per tracking state, plus relocalizations, reinitializations, loops,
            merges and culled keyframes (``mapping.cull_keyframe_share``).
        ate: the evaluation (``pyvslam.evaluation.AteResult``) or None without ground truth.
        out_dir: the results folder, or None when nothing was written.
        partial: True when the run stopped before the last frame.
        seconds: wall-clock seconds spent processing frames.
        breaks: each map given up (``frame``, ``reason``; ``merged_at`` once joined again).
        losses: each loss of the camera (first ``frame``, ``frames`` lost, how it ``ended``,
            ``at`` which frame).
        loops, merges: each loop closed and each map merged (frame, keyframes, inliers, the
            Sim(3)'s scale), as ``run.json`` lists them.
    """

    sequence: str
    filter: str
    trajectory: Trajectory
    keyframes: Trajectory
    frames: list[dict[str, Any]]
    counts: dict[str, int]
    ate: Any = None
    out_dir: Path | None = None
    partial: bool = False
    seconds: float = 0.0
    breaks: list[dict[str, Any]] = field(default_factory=list)
    losses: list[dict[str, Any]] = field(default_factory=list)
    loops: list[dict[str, Any]] = field(default_factory=list)
    merges: list[dict[str, Any]] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return len(self.frames) / self.seconds if self.seconds > 0 else 0.0

    @property
    def n_posed(self) -> int:
        return len(self.trajectory)

    def failure(self) -> str | None:
        """Why the run posed no frame at all (a set-up that cannot work), else None."""
        if self.n_posed or not self.frames:
            return None
        states = ", ".join(
            f"{n} {name}" for name, n in self.counts.items() if n and name in TrackState.__members__
        )
        hint = ""
        if self.counts.get("SKIPPED") == len(self.frames):
            hint = "; no frame could be read (see the warnings above)"
        elif self.counts.get("NOT_INITIALIZED") == len(self.frames):
            hint = (
                "; the map never initialized: too few features, too little motion, or a "
                "camera file that does not fit the images"
            )
        return f"{self.sequence}: no frame was posed ({states}){hint}"

    def summary(self) -> str:
        """One line: frames posed and why the others were not, keyframes, speed, ATE when known.

        ``KITTI/07 [none]: 156/160 frames posed (4 before initialization), 35 keyframes,
        12.3 frames/s, ATE RMSE 0.283 m (sim3-aligned)``
        """
        why = ", ".join(f"{n} {_UNPOSED[state]}" for state, n in self.unposed().items() if n)
        text = (
            f"{self.sequence} [{self.filter}]: {self.n_posed}/{len(self.frames)} frames posed"
            + (f" ({why})" if why else "")
            + f", {len(self.keyframes)} keyframes, {self.fps:.1f} frames/s"
        )
        if self.counts.get("reinitializations"):
            text += f", {self.counts['reinitializations']} reinitializations"
        for what in ("loops", "merges"):
            n = len(getattr(self, what))
            if n:
                text += f", {n} {what[:-1] if n == 1 else what}"
        if self.ate is not None:
            n_seg = max(len(self.ate.segments), 1)
            text += f", ATE RMSE {self.ate.rmse:.3f} m ({self.ate.align}-aligned"
            text += f", {n_seg} segments each aligned, pooled)" if n_seg > 1 else ")"
        if self.partial:
            text += " (partial)"
        return text

    def unposed(self) -> dict[str, int]:
        """Frames without a pose, by their state (``NOT_INITIALIZED``, ``LOST``, ``SKIPPED``)."""
        times = np.array([rec["timestamp"] for rec in self.frames], np.float64)
        posed = np.isin(times, self.trajectory.timestamps)
        out = dict.fromkeys(_UNPOSED, 0)
        for rec, has_pose in zip(self.frames, posed, strict=True):
            if not has_pose:
                out[rec["state"] if rec["state"] in out else "LOST"] += 1
        return out


_UNPOSED = {"NOT_INITIALIZED": "before initialization", "LOST": "lost", "SKIPPED": "unreadable"}


def resolve_config(config: Any) -> cfg.VOConfig:
    """A VOConfig from None, a VOConfig, a dict of overrides, a preset name or a YAML path
    (:func:`pyvslam.config.resolve`)."""
    return cfg.resolve(config)


def _check_max_frames(max_frames: Any) -> int | None:
    if max_frames is None:
        return None
    if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 1:
        raise cfg.ConfigError(f"max_frames must be a positive integer, got {max_frames!r}")
    return max_frames


def _filter_name(spec: str | None, flt: KeypointFilter | None) -> str:
    if flt is None:
        return "none"
    return str(getattr(flt, "name", spec))


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt while a run is going, so it ends the same clean way."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _frame_record(res: Any) -> dict[str, Any]:
    return {
        "index": res.index,
        "timestamp": res.timestamp,
        "state": TrackState(res.state).name,
        "keypoints": res.n_keypoints,
        "kept": res.n_kept,
        "repeated": res.n_repeated,
        "matches": res.n_matches,
        "inliers": res.n_inliers,
        "map_points": res.n_map_points,
        "keyframe": bool(res.is_keyframe),
        "timings_ms": {k: round(float(v), 3) for k, v in res.timings_ms.items()},
        "filter_stats": res.filter_stats,
    }


def _skipped_record(index: int, timestamp: float, error: str) -> dict[str, Any]:
    return {
        "index": index,
        "timestamp": timestamp,
        "state": TrackState.SKIPPED.name,
        "keypoints": 0,
        "kept": 0,
        "repeated": 0,
        "matches": 0,
        "inliers": 0,
        "map_points": 0,
        "keyframe": False,
        "timings_ms": {},
        "filter_stats": None,
        "error": error,
    }


def map_segments(
    traj: Trajectory, records: list[dict[str, Any]], breaks: list[dict[str, Any]]
) -> tuple[list[Trajectory], list[tuple[int, int]]]:
    """The trajectory cut where each new map begins, with each piece's (first, last) frame.

    A break at frame ``k`` (``VisualOdometry.breaks``) lets the old map go: every pose from
    frame ``k``'s timestamp on belongs to a later map, unless the later map was merged into
    the earlier one (the break holds ``merged_at``), which makes them one trajectory. Frame
    indices come from the per-frame ``records`` (``index``, ``timestamp``).
    """
    from .evaluation import split_at_times

    time_of = {int(rec["index"]): float(rec["timestamp"]) for rec in records}
    cuts = [b for b in breaks if "merged_at" not in b and int(b["frame"]) in time_of]
    starts = [time_of[int(b["frame"])] for b in cuts]
    pieces = split_at_times(traj, starts)
    index_of = {float(rec["timestamp"]): int(rec["index"]) for rec in records}
    frames = [
        (index_of.get(float(p.timestamps[0]), -1), index_of.get(float(p.timestamps[-1]), -1))
        for p in pieces
    ]
    return pieces, frames


def run(
    seq: str | None = None,
    *,
    data_root: str | Path | None = None,
    images: str | Path | None = None,
    video: str | Path | None = None,
    camera: str | Path | None = None,
    filter: str | KeypointFilter | None = "none",
    filter_args: dict[str, str] | None = None,
    config: Any = None,
    seed: int = 0,
    out: str | Path | None = None,
    write: bool = True,
    overwrite: bool = False,
    evaluate: bool = True,
    max_frames: int | None = None,
    progress: bool = False,
    viz: bool = False,
    rrd: str | Path | None = None,
    blackout: str | tuple[int, int] | None = None,
) -> RunResult:
    """Run the monocular odometry over one sequence.

    Args:
        seq: a sequence name (``KITTI/07``, ``TUM/fre1_room``); None with no ``images`` or
            ``video`` runs the demo clip shipped in ``data/``.
        data_root: where datasets live (else ``PYVSLAM_DATA``, else ``./data``).
        images, video, camera: an image folder or a video file, with its camera file.
        filter: ``none``, ``ggcm``, ``yolo``, ``module:Class``, or a filter object.
        filter_args: ``key=value`` strings for the filter (``{"classes": "6"}``).
        config: a VOConfig, a dict of overrides or a YAML file.
        seed: the run's seed; the same seed gives the same trajectory bit for bit.
        out: the results folder (default ``results/<seq>/<filter>/<time>/``).
        write: write the results folder at all (False for quick experiments).
        overwrite: allow a folder that already holds a finished run.
        evaluate: compute the ATE when the sequence has ground truth.
        max_frames: stop after this many frames (the run is then not partial).
        progress: show a progress bar.
        viz: stream the run to a rerun viewer it starts (the ``viz`` extra).
        rrd: write the same recording to this ``.rrd`` file. With ``viz`` or ``rrd`` the
            results folder also gets ``frames.npz`` (keypoints and their fates, for ``view``).
        blackout: frames ``(first, last)`` or ``"first-last"`` (both included) replaced by black
            images, to see the odometry lose the camera and find it again; ``run.json`` says so.
    Returns:
        A :class:`RunResult`.
    """
    from .datasets import open_sequence
    from .odometry import VisualOdometry
    from .results import claim, default_out_dir

    vo_config = resolve_config(config)
    seed = cfg.check_seed(seed)
    n_total = _check_max_frames(max_frames)
    sequence = open_sequence(seq, data_root=data_root, images=images, video=video, camera=camera)
    sequence.check_setup()  # a camera of another size, float images: stop before any frame
    if blackout is not None:
        from .datasets.blackout import BlackedOut, parse_frames

        first, last = parse_frames(blackout) if isinstance(blackout, str) else blackout
        sequence = BlackedOut(sequence, int(first), int(last))
    if isinstance(filter, str) or filter is None:
        flt = make_filter(filter, filter_args)
    else:
        flt = filter
    fname = _filter_name(filter if isinstance(filter, str) else None, flt)
    n_total = len(sequence) if n_total is None else min(len(sequence), n_total)
    cv2.setRNGSeed(seed)
    # Built before the results folder is claimed: a set-up it refuses leaves no lock behind.
    viewer = None
    if viz or rrd is not None:
        from .viz.live import LiveViewer

        viewer = LiveViewer(fname, sequence.camera, spawn=viz, rrd=rrd)
    vo = VisualOdometry(
        sequence.camera,
        vo_config,
        keypoint_filter=flt,
        seed=seed,
        record_keypoints=viewer is not None,
    )
    folder = None
    if write:
        path = Path(out) if out is not None else default_out_dir(sequence.name, fname)
        folder = claim(path, overwrite=overwrite)
    state = _RunState(
        sequence=sequence,
        filter_name=fname,
        vo=vo,
        config=vo_config,
        seed=seed,
        folder=folder,
        n_total=n_total,
        evaluate=evaluate,
    )
    state.viewer = viewer
    try:
        with _sigterm_as_interrupt():
            state.process_all(progress)
        return state.finish(partial=False)
    except BaseException as exc:
        # Interrupted or failed: keep what was computed, marked partial, then re-raise.
        try:
            state.finish(partial=True)
        except PyVslamError as save_exc:  # a known cause (a full disk): one line, no traceback
            log.error("could not write the partial results: %s", save_exc)
        except Exception:  # the original error matters more than a failure to save
            log.exception("could not write the partial results")
        interrupt = interrupt_in_chain(exc)
        if interrupt is not None and interrupt is not exc:
            # the signal landed inside compiled code, which reported it as another error
            raise KeyboardInterrupt(*interrupt.args) from exc
        raise
    finally:
        if folder is not None:
            folder.release()


class _RunState:
    """The loop over frames and the writing of results, kept out of :func:`run`'s signature."""

    def __init__(
        self,
        *,
        sequence: Any,
        filter_name: str,
        vo: Any,
        config: cfg.VOConfig,
        seed: int,
        folder: Any,
        n_total: int,
        evaluate: bool,
    ) -> None:
        self.sequence, self.filter_name, self.vo = sequence, filter_name, vo
        self.config, self.seed, self.folder = config, seed, folder
        self.n_total, self.do_evaluate = n_total, evaluate
        self.records: list[dict[str, Any]] = []
        self.seconds = 0.0
        self.checkpoints = {"count": 0, "seconds": 0.0}  # written while the run went
        self.result: RunResult | None = None
        self.viewer: Any = None  # viz.live.LiveViewer with --viz/--rrd

    def process_all(self, progress: bool) -> None:
        from tqdm import tqdm

        from .odometry import prepared_frames

        # in a log file (stderr not a terminal) one redraw a second, not one a frame
        bar = tqdm(
            total=self.n_total,
            disable=not progress,
            unit="frame",
            dynamic_ncols=True,
            desc=self.sequence.name,
            mininterval=0.1 if sys.stderr.isatty() else 1.0,
        )
        start = time.perf_counter()
        saved_at, save_s = start, 0.0  # the last checkpoint: when, and how long it took
        frames = prepared_frames(
            self.vo,
            self.sequence.frame,
            range(self.n_total),
            threaded=self.config.features.frontend_thread,
        )
        try:
            for index, prepared in frames:
                self._process_one(index, prepared)
                self.seconds = time.perf_counter() - start
                last = self.records[-1]
                bar.set_postfix(
                    fps=f"{len(self.records) / max(self.seconds, 1e-9):.1f}",
                    state=last["state"],
                    map=last["map_points"],
                    refresh=False,
                )
                bar.update(1)
                now = time.perf_counter()
                if self.folder is not None and now - saved_at >= max(
                    CHECKPOINT_S, save_s / CHECKPOINT_SHARE
                ):
                    self.write(partial=True, with_eval=False)
                    saved_at = time.perf_counter()
                    save_s = saved_at - now
                    self.checkpoints["count"] += 1
                    self.checkpoints["seconds"] += save_s
        finally:
            frames.close()  # stops the front-end threads (after their current frames)
            bar.close()

    def _process_one(self, index: int, prepared: Any) -> None:
        if isinstance(prepared, DatasetError):
            # A corrupt or missing image is counted and skipped, not fatal.
            log.warning("skipping frame %d: %s", index, prepared)
            ts = float(self.sequence.timestamps[index])
            self.records.append(_skipped_record(index, ts, str(prepared)))
            if self.viewer is not None:
                self.viewer.frame(None, None, self.records[-1], self.vo)
            return
        res = self.vo.process(prepared)
        self.records.append(_frame_record(res))
        if self.viewer is not None:
            self.viewer.frame(prepared, res, self.records[-1], self.vo)

    def counts(self) -> dict[str, int]:
        from .odometry import EVENTS

        out = {state.name: 0 for state in TrackState}
        for rec in self.records:
            out[rec["state"]] += 1
        vo_counts = getattr(self.vo, "counts", {}) or {}
        for key in EVENTS:
            out[key] = int(vo_counts.get(key, 0))
        return out

    def finish(self, partial: bool) -> RunResult:
        if self.result is not None and not partial:
            return self.result
        self._finish_vo(partial)
        traj, kfs = self.vo.trajectory(), self.vo.keyframe_trajectory()
        ate = None
        gt = getattr(self.sequence, "ground_truth", None)
        if self.do_evaluate and gt is not None and len(traj) >= 3:
            ate = self._evaluate(traj, gt)
        self.result = RunResult(
            sequence=self.sequence.name,
            filter=self.filter_name,
            trajectory=traj,
            keyframes=kfs,
            frames=self.records,
            counts=self.counts(),
            ate=ate,
            out_dir=self.folder.path if self.folder is not None else None,
            partial=partial,
            seconds=self.seconds,
            breaks=list(getattr(self.vo, "breaks", [])),
            losses=list(getattr(self.vo, "losses", [])),
            loops=list(getattr(self.vo, "loops", [])),
            merges=list(getattr(self.vo, "merges", [])),
        )
        if self.folder is not None:
            self.write(partial=partial, with_eval=True)
        if self.viewer is not None:
            self.viewer.finish(self.result, self.vo.surviving_points())
        return self.result

    def _finish_vo(self, partial: bool) -> None:
        """The odometry's last deferred window (``backend.deferred_s``) into the map, and its
        helper process let go."""
        if not partial:
            self.vo.close()
            return
        try:  # after an error or an interrupt: the trajectory so far matters more
            self.vo.close()
        except Exception:
            log.exception("the last bundle adjustment could not be applied")

    def _evaluate(self, traj: Trajectory, gt: Trajectory) -> Any:
        """Sim(3) ATE per map segment (a new map has its own scale), errors pooled."""
        from .errors import EvaluationError
        from .evaluation import evaluate_segments

        segments, frames = map_segments(traj, self.records, getattr(self.vo, "breaks", []))
        try:
            return evaluate_segments(segments, gt, align="sim3", frames=frames)
        except EvaluationError as exc:
            log.warning("no evaluation: %s", exc)
            return None

    def write(self, partial: bool, with_eval: bool) -> None:
        """Write every output file of the run (atomically), as far as it got."""
        from . import io
        from .results import versions

        f = self.folder
        traj = self.vo.trajectory()
        io.write_tum(f.file("trajectory.tum"), traj)
        if getattr(self.sequence, "family", "") == "KITTI":
            io.write_kitti(f.file("trajectory.kitti"), traj)
        io.write_tum(f.file("keyframes.tum"), self.vo.keyframe_trajectory())
        io.write_ply(f.file("map.ply"), np.asarray(self.vo.surviving_points(), np.float64))
        if self.viewer is not None:
            self.viewer.frames.write(f.file("frames.npz"))
        result = self.result if with_eval else None
        ate = result.ate if result is not None else None
        if ate is not None:
            io.write_json(f.file("ate.json"), ate.as_dict())
        io.write_json(
            f.file("run.json"),
            {
                "sequence": self.sequence.name,
                "filter": self.filter_name,
                "seed": self.seed,
                "partial": partial,
                "frames_total": len(self.sequence),
                "frames_processed": len(self.records),
                "frames_posed": len(traj),
                "seconds": round(self.seconds, 3),
                "fps": round(len(self.records) / self.seconds, 3) if self.seconds > 0 else 0.0,
                "checkpoints": {k: round(v, 3) for k, v in self.checkpoints.items()},
                "counts": self.counts(),
                "breaks": list(getattr(self.vo, "breaks", [])),
                "losses": list(getattr(self.vo, "losses", [])),
                "loops": list(getattr(self.vo, "loops", [])),
                "merges": list(getattr(self.vo, "merges", [])),
                "blackout": getattr(self.sequence, "blackout", None),
                "ate": ate.as_dict() if ate is not None else None,
                "config": cfg.to_dict(self.config),
                "versions": versions(),
                "frames": self.records,
            },
        )
        if ate is not None:
            # Plots last: drawing is the slowest part (matplotlib), and an interrupt that lands
            # there must find the trajectory and run.json already written and in agreement.
            from .evaluation.plots import save_plots

            save_plots(ate, f.path, title=f"{self.sequence.name} [{self.filter_name}]")
