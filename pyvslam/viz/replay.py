"""``python -m pyvslam view``: replay finished runs from their results folders, side by side.

A results folder holds what a run wrote (:mod:`pyvslam.results`): ``trajectory.tum``,
``keyframes.tum``, ``map.ply``, ``run.json`` and, from a run with ``--viz`` or ``--rrd``,
``frames.npz`` (each frame's keypoints and their fates, :mod:`pyvslam.viz.live`). The images and
the ground truth come from the sequence itself, opened by the name in ``run.json`` (under
``data_root``); without it the replay shows the 3-D part alone. With ground truth every run is
Sim(3)-aligned to it, so runs of one sequence share one world.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError, OutputError, PyVslamError
from .live import frame_scalars, jpeg
from .rerun_log import Recording

log = logging.getLogger(__name__)


@dataclass
class ResultsFolder:
    """One run's files, read back. Arrays in the run's own world frame."""

    path: Path
    label: str
    run: dict[str, Any]
    trajectory: Any  # Trajectory
    keyframes: Any  # Trajectory
    map_xyz: np.ndarray  # (N, 3)
    frames: dict[str, np.ndarray] | None  # frames.npz, or None


def read_results(path: str | Path) -> ResultsFolder:
    """Read a results folder; an OutputError names the file that is missing."""
    from .. import io

    path = Path(path)
    for name in ("run.json", "trajectory.tum"):
        if not (path / name).is_file():
            raise OutputError(f"{path} is not a results folder: {name} is missing")
    run = json.loads((path / "run.json").read_text())
    kfs = path / "keyframes.tum"
    ply = path / "map.ply"
    frames = None
    if (path / "frames.npz").is_file():
        with np.load(path / "frames.npz") as npz:
            frames = {k: npz[k] for k in npz.files}
    else:
        log.info("%s has no frames.npz (a run without --viz/--rrd): no keypoints", path)
    return ResultsFolder(
        path=path,
        label=str(run.get("filter", path.name)),
        run=run,
        trajectory=io.read_tum(path / "trajectory.tum"),
        keyframes=io.read_tum(kfs) if kfs.is_file() and kfs.stat().st_size else None,
        map_xyz=io.read_ply(ply)[0] if ply.is_file() else np.zeros((0, 3)),
        frames=frames,
    )


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising ||dst - (s R src + t)||; src, dst (N, 3) matched points."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, D, Vt = np.linalg.svd(b.T @ a / len(src))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / (a**2).sum(1).mean())
    return s, R, mu_d - s * R @ mu_s


def sim3_of(ate: Any, trajectory: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """The Sim(3) an evaluation applied to ``trajectory``: estimate world -> ground truth."""
    t = trajectory.timestamps
    nearest = np.clip(np.searchsorted(t, ate.timestamps), 1, len(t) - 1)
    nearest -= np.abs(t[nearest - 1] - ate.timestamps) < np.abs(t[nearest] - ate.timestamps)
    return umeyama(trajectory.T_world_cam[nearest, :3, 3], ate.est_aligned)


def _transform(sim3: tuple[float, np.ndarray, np.ndarray], xyz: np.ndarray) -> np.ndarray:
    s, R, t = sim3
    return s * xyz @ R.T + t if len(xyz) else xyz


def _poses(sim3, T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses through a Sim(3): rotations turned, positions moved (scale dropped)."""
    R = sim3[1]
    out = T.copy()
    out[:, :3, :3] = R @ T[:, :3, :3]
    out[:, :3, 3] = _transform(sim3, T[:, :3, 3])
    return out


def _open(folder: ResultsFolder, data_root: str | Path | None) -> Any:
    from ..datasets import open_sequence

    name = folder.run.get("sequence")
    try:
        return open_sequence(None if name == "demo/kitti07" else name, data_root=data_root)
    except PyVslamError as exc:
        log.warning(
            "%s: sequence %r not opened (%s): no images, no ground truth", folder.path, name, exc
        )
        return None


def view(
    folders: list[str | Path],
    *,
    data_root: str | Path | None = None,
    spawn: bool = True,
    rrd: str | Path | None = None,
    images: bool = True,
) -> int:
    """Replay results folders into one recording; returns the number of frames logged.

    Args:
        folders: results folders, shown side by side (runs of one sequence share a world
            when it has ground truth).
        data_root: where the sequences live (images, ground truth).
        spawn: open a rerun viewer; rrd: write the recording to this file.
        images: log each frame's image (needs the sequence).
    """
    runs = [read_results(f) for f in folders]
    labels = _unique([r.label for r in runs])
    rec = Recording(labels, spawn=spawn, rrd=rrd)
    players, gt_logged = [], False
    for label, folder in zip(labels, runs, strict=True):
        seq = _open(folder, data_root)
        sim3 = _alignment(folder, seq)
        if sim3 is not None and not gt_logged:
            rec.ground_truth(seq.ground_truth.T_world_cam[:, :3, 3])
            gt_logged = True
        if seq is not None:
            rec.camera(label, seq.camera.K, (seq.camera.width, seq.camera.height))
        players.append(_Player(rec, label, folder, seq if images else None, sim3))
    # frame by frame across the runs, so that every column advances together as it loads
    indices = sorted({i for p in players for i in p.records})
    for index in indices:
        rec.set_frame(index)
        for p in players:
            p.log_frame(index)
    for p in players:
        p.log_map()
    rec.close()
    return max((len(p.records) for p in players), default=0)


def _unique(labels: list[str]) -> list[str]:
    out: list[str] = []
    for label in labels:
        safe = "".join(c if c.isalnum() or c in "_-=." else "_" for c in label)
        candidate, k = safe, 2
        while candidate in out:
            candidate, k = f"{safe}_{k}", k + 1
        out.append(candidate)
    return out


def _alignment(folder: ResultsFolder, seq: Any):
    """The run's Sim(3) to its ground truth, or None without one."""
    gt = getattr(seq, "ground_truth", None)
    if gt is None or len(folder.trajectory) < 3:
        return None
    from ..evaluation import evaluate

    try:
        return sim3_of(evaluate(folder.trajectory, gt, align="sim3"), folder.trajectory)
    except PyVslamError as exc:
        log.warning("%s: not aligned to the ground truth: %s", folder.path, exc)
        return None


class _Player:
    """One run's frames, logged one at a time into a shared recording."""

    def __init__(self, rec: Recording, label: str, folder: ResultsFolder, seq: Any, sim3):
        self.rec, self.label, self.folder, self.seq, self.sim3 = rec, label, folder, seq, sim3
        traj = folder.trajectory
        self.T = _poses(sim3, traj.T_world_cam) if sim3 is not None else traj.T_world_cam
        kfs = folder.keyframes
        self.kf_t = kfs.timestamps if kfs is not None else np.zeros(0)
        self.kf_xyz = kfs.T_world_cam[:, :3, 3] if kfs is not None else None
        if self.kf_xyz is not None and sim3 is not None:
            self.kf_xyz = _transform(sim3, self.kf_xyz)
        fr = folder.frames
        self.rows = {int(i): k for k, i in enumerate(fr["index"])} if fr is not None else {}
        self.records = {int(r["index"]): r for r in folder.run.get("frames", [])}

    def log_frame(self, index: int) -> None:
        """Everything this run knew at frame ``index`` (nothing if it did not process it)."""
        record = self.records.get(index)
        if record is None:
            return
        rec, label, traj = self.rec, self.label, self.folder.trajectory
        rec.scalars(label, frame_scalars(record))
        k = np.flatnonzero(np.abs(traj.timestamps - record["timestamp"]) < 1e-6)
        if len(k):
            rec.pose(label, self.T[k[0]])
            rec.path_so_far(label, self.T[: k[0] + 1, :3, 3])
        if self.kf_xyz is not None and record.get("keyframe"):
            rec.keyframes(label, self.kf_xyz[self.kf_t <= record["timestamp"] + 1e-6])
        if self.seq is not None and record["state"] != "SKIPPED":
            try:
                rec.image(label, jpeg(self.seq.frame(index).image))
            except DatasetError as exc:
                log.warning("frame %d: no image: %s", index, exc)
        if index in self.rows:
            _log_keypoints(rec, label, self.folder.frames, self.rows[index])

    def log_map(self) -> None:
        """The run's surviving map points (logged once, at its last frame)."""
        xyz = self.folder.map_xyz
        self.rec.map_points(
            self.label, _transform(self.sim3, xyz) if self.sim3 is not None else xyz
        )


def _log_keypoints(rec: Recording, label: str, fr: dict[str, np.ndarray], row: int) -> None:
    a, b = fr["kept_offsets"][row], fr["kept_offsets"][row + 1]
    c, d = fr["dropped_offsets"][row], fr["dropped_offsets"][row + 1]
    rec.keypoints(
        label,
        fr["kept_xy"][a:b],
        fr["kept_fate"][a:b],
        fr["dropped_xy"][c:d],
        fr["dropped_class"][c:d],
    )
