"""The viewer of a run in progress (``run --viz`` / ``--rrd``) and its ``frames.npz``.

:class:`LiveViewer` is what :func:`pyvslam.run` calls once per frame and at the end; it sends
the frame to rerun (through :mod:`pyvslam.viz.rerun_log`, the only rerun import) and keeps each
frame's keypoints and their fates for ``frames.npz``, which :mod:`pyvslam.viz.replay` reads.
Nothing of this runs, or is imported, in a run without ``--viz`` or ``--rrd``.

``frames.npz`` (one row per processed frame F, keypoints concatenated over frames):

- ``index`` (F,) int64 frame index; ``kept_offsets``, ``dropped_offsets`` (F + 1,) int64:
  frame f's kept keypoints are rows ``kept_offsets[f]:kept_offsets[f + 1]``.
- ``kept_xy`` (K, 2) float32 pixels, ``kept_fate`` (K,) uint8 (``fates`` names the codes).
- ``dropped_xy`` (D, 2) float32 pixels, ``dropped_class`` (D,) int16 (-1: no class).
"""

from __future__ import annotations

import io as _io
import logging
import queue
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .rerun_log import FATES, STAGES, Recording

JPEG_QUALITY = 80

log = logging.getLogger(__name__)


def frame_scalars(record: dict[str, Any]) -> dict[str, float]:
    """The per-frame numbers plotted in the viewer, from a run.json frame record."""
    out = {
        name: float(record.get(name, 0) or 0)
        for name in ("keypoints", "kept", "repeated", "matches", "inliers", "map_points")
    }
    out["dropped"] = out["keypoints"] - out["kept"]
    from ..types import TrackState

    out["state"] = float(TrackState[record["state"]].value)
    for stage in STAGES:
        out[f"ms/{stage}"] = float(record.get("timings_ms", {}).get(stage, 0.0))
    return out


def jpeg(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return buf.tobytes() if ok else b""


class FrameLog:
    """Each frame's keypoints and fates, written as ``frames.npz``."""

    def __init__(self) -> None:
        self.index: list[int] = []
        self.kept: list[tuple[np.ndarray, np.ndarray]] = []
        self.dropped: list[tuple[np.ndarray, np.ndarray]] = []

    def add(self, index: int, detail: Any) -> None:
        self.index.append(index)
        if detail is None:  # a frame that was not read: no keypoints
            detail_kept = (np.zeros((0, 2), np.float32), np.zeros(0, np.uint8))
            detail_dropped = (np.zeros((0, 2), np.float32), np.zeros(0, np.int16))
        else:
            detail_kept = (detail.points_xy, detail.fate)
            detail_dropped = (detail.dropped_xy, detail.dropped_class)
        self.kept.append(detail_kept)
        self.dropped.append(detail_dropped)

    def write(self, path: str | Path) -> None:
        from ..io import atomic_write

        def offsets(parts):
            return np.r_[0, np.cumsum([len(p[0]) for p in parts])].astype(np.int64)

        def stack(parts, k, shape, dtype):
            arrays = [np.asarray(p[k], dtype).reshape(shape) for p in parts]
            return np.concatenate(arrays) if arrays else np.zeros(shape, dtype)

        buf = _io.BytesIO()
        np.savez_compressed(
            buf,
            index=np.asarray(self.index, np.int64),
            fates=np.asarray(FATES),
            kept_offsets=offsets(self.kept),
            dropped_offsets=offsets(self.dropped),
            kept_xy=stack(self.kept, 0, (-1, 2), np.float32),
            kept_fate=stack(self.kept, 1, (-1,), np.uint8),
            dropped_xy=stack(self.dropped, 0, (-1, 2), np.float32),
            dropped_class=stack(self.dropped, 1, (-1,), np.int16),
        )
        with atomic_write(path, "wb") as handle:
            handle.write(buf.getvalue())


def loop_segments(vo: Any) -> list[np.ndarray]:
    """(2, 3) keyframe positions joined by each loop closed and each merge of ``vo``, now."""
    where = {kf.id: kf.T_world_cam[:3, 3].copy() for kf in vo.atlas.poses.keyframes}
    links = [*getattr(vo, "loops", []), *getattr(vo, "merges", [])]
    return [np.stack([where[x["keyframe"]], where[x["matched_keyframe"]]]) for x in links]


class LiveViewer:
    """Streams a run to rerun frame by frame and keeps what ``frames.npz`` needs.

    The tracking thread only hands each frame's arrays over; a worker thread encodes the image
    and talks to rerun (JPEG encoding and rerun's serialization are most of the cost), so a
    recorded run slows down as little as possible.

    Args:
        label: the run's label in the viewer (its filter's name).
        camera: the sequence's camera (intrinsics and image size).
        spawn: open a rerun viewer; rrd: also (or only) write the recording to this file.
    """

    def __init__(self, label: str, camera: Any, *, spawn: bool, rrd: str | Path | None) -> None:
        self.label = label
        self.rec = Recording([label], spawn=spawn, rrd=rrd)
        self.rec.camera(label, camera.K, (camera.width, camera.height))
        self.frames = FrameLog()
        self._path: list[np.ndarray] = []
        self._n_loops = 0
        self._queue: queue.Queue = queue.Queue(maxsize=8)  # bounded: memory stays flat
        self._worker = threading.Thread(target=self._drain, name="pyvslam-viz", daemon=True)
        self._worker.start()

    def frame(self, prepared: Any, result: Any, record: dict[str, Any], vo: Any) -> None:
        """Log one processed frame: ``prepared`` from the front end, ``result`` its
        :class:`~pyvslam.odometry.FrameResult` (both None for a skipped frame), ``record`` its
        run.json record; ``vo`` the odometry (its keyframes and map, read here)."""
        self.frames.add(record["index"], getattr(result, "detail", None))
        item: dict[str, Any] = {"index": record["index"], "scalars": frame_scalars(record)}
        if result is not None:
            item.update(image=prepared.frame.image, detail=result.detail)
            if result.T_world_cam is not None:
                item["pose"] = result.T_world_cam
                self._path.append(result.T_world_cam[:3, 3])
                item["path"] = np.asarray(self._path)
            if result.is_keyframe:  # read now: the map changes while the worker logs
                item["keyframes"] = vo.keyframe_trajectory().T_world_cam[:, :3, 3]
                item["map"] = vo.surviving_points()
                links = loop_segments(vo)
                if len(links) != self._n_loops:  # a loop or merge moved the path so far
                    self._n_loops = len(links)
                    self._path = list(vo.trajectory().T_world_cam[:, :3, 3])
                    item["path"], item["loops"] = np.asarray(self._path), links
        self._queue.put(item)

    def _drain(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._log(item)
            except Exception:  # the viewer must never stop the run
                log.exception("viewer: frame %d not logged", item["index"])

    def _log(self, item: dict[str, Any]) -> None:
        run, rec = self.label, self.rec
        rec.set_frame(item["index"])
        rec.scalars(run, item["scalars"])
        if "image" not in item:
            return
        rec.image(run, jpeg(item["image"]))
        d = item["detail"]
        rec.keypoints(run, d.points_xy, d.fate, d.dropped_xy, d.dropped_class)
        if "pose" in item:
            rec.pose(run, item["pose"])
            rec.path_so_far(run, item["path"])
        if "keyframes" in item:
            rec.keyframes(run, item["keyframes"])
            rec.map_points(run, item["map"])
        if "loops" in item:
            rec.loops(run, item["loops"])

    def finish(self, result: Any, map_xyz: np.ndarray) -> None:
        """The final trajectory, keyframes and map (N, 3); the ground truth aligned to them."""
        if not self._worker.is_alive():  # finished already (a run that failed while finishing)
            return
        self._queue.put(None)
        self._worker.join()
        run, rec = self.label, self.rec
        rec.set_frame(result.frames[-1]["index"] if result.frames else 0)
        if len(result.trajectory):
            rec.path_so_far(run, result.trajectory.T_world_cam[:, :3, 3])
        if len(result.keyframes):
            rec.keyframes(run, result.keyframes.T_world_cam[:, :3, 3])
        rec.map_points(run, map_xyz)
        if result.ate is not None:
            from .replay import sim3_of

            s, R, t = sim3_of(result.ate, result.trajectory)
            # the ground truth into the estimate's frame: the inverse of the estimate's alignment
            rec.ground_truth(((result.ate.gt_positions - t) @ R) / s)
        self.rec.close()
