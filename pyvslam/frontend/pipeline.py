"""The front end of a frame: detect ORB keypoints, ask the filter, undistort; and its threads.

Detection leaves out the keypoints of repeated texture (a near-identical twin close by, see
:meth:`~pyvslam.frontend.features.OrbExtractor.detect_distinct`), in filtered and unfiltered
runs alike; the filter sees the keypoints detection returns. The front end reads only the image
(and the filter's own state), never the map, so :func:`prepared_frames` can run it in worker
threads a few frames ahead of the tracking.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from ..camera import Camera
from ..config import FeatureConfig
from ..errors import DatasetError
from ..filters import (
    KeypointFilter,
    call_filter,
    validate_detection_mask,
    validate_keep_mask,
    validate_stats,
)
from ..types import Frame, Keypoints
from .features import OrbExtractor


@dataclass(frozen=True)
class Corners:
    """ORB's candidate corners of one frame (:meth:`FrontEnd.corners`)."""

    found: tuple[list, np.ndarray]  # (cv2.KeyPoint list, (N, 2) positions)
    ms: float  # time taken, counted in the frame's detect time


@dataclass(frozen=True)
class PreparedFrame:
    """One frame after the front end (:meth:`FrontEnd.prepare`), ready for tracking."""

    frame: Frame
    keypoints: Keypoints  # after the filter
    uv: np.ndarray  # (N, 2) undistorted pixel coordinates of the keypoints
    n_detected: int  # before the filter (repeated texture already left out)
    n_repeated: int  # left out as repeated texture (OrbExtractor.detect_distinct)
    filter_stats: dict | None
    detect_ms: float
    filter_ms: float
    read_ms: float = 0.0  # set by prepared_frames: decoding the image
    dropped: tuple[np.ndarray, np.ndarray] | None = None  # record_keypoints: (xy, class)


class FrontEnd:
    """Detection, the filter hook and undistortion for one camera.

    Args:
        camera: the sequence's intrinsics (for undistortion).
        config: ORB settings.
        keypoint_filter: called on every frame after detection, before matching.
        record_keypoints: keep the dropped keypoints (and the filter's class of each) in
            :attr:`PreparedFrame.dropped`, for the viewer.
    """

    def __init__(
        self,
        camera: Camera,
        config: FeatureConfig,
        keypoint_filter: KeypointFilter | None,
        record_keypoints: bool = False,
    ) -> None:
        self.camera = camera
        self.record_keypoints = record_keypoints
        self.config = config
        self.keypoint_filter = keypoint_filter
        self._extractor = OrbExtractor(config)
        self._corner_extractor = OrbExtractor(config)  # for the reading thread

    def corners(self, frame: Frame) -> Corners | None:
        """ORB's candidate corners of a frame, the first step of :meth:`prepare`.

        It reads only the image (with its own ORB objects), so :func:`prepared_frames` runs it
        in the thread that decodes the images. None when the filter sets a detection mask: the
        filter is then asked in :meth:`prepare`, in frame order.
        """
        if self._uses_detection_mask():
            return None
        t0 = time.perf_counter()
        found = self._corner_extractor.candidates(frame.image, None)
        return Corners(found, ms_since(t0))

    def prepare(self, frame: Frame, corners: Corners | None = None) -> PreparedFrame:
        """The front end of one frame: detect, filter, undistort.

        Called in frame order, it gives the same result in any thread. ``corners`` is what
        :meth:`corners` found for this frame, if it ran already.
        """
        flt = self.keypoint_filter
        if flt is not None and hasattr(flt, "on_frame"):
            call_filter(flt, "on_frame", frame.index, frame.timestamp)  # it must know which frame
        t0 = time.perf_counter()
        detected, n_repeated = self._detect(frame.image, corners)
        detect_ms = ms_since(t0) + (corners.ms if corners is not None else 0.0)
        t0 = time.perf_counter()
        kps, stats, keep = self._filter(frame.image, detected)
        filter_ms = ms_since(t0)
        uv = self.camera.undistort_points(kps.points_xy)
        dropped = None
        if self.record_keypoints and keep is not None:
            dropped = _dropped(flt, frame.image, detected.points_xy[~keep])
        return PreparedFrame(
            frame, kps, uv, len(detected), n_repeated, stats, detect_ms, filter_ms, dropped=dropped
        )

    def _uses_detection_mask(self) -> bool:
        flt = self.keypoint_filter
        return flt is not None and self.config.use_detection_mask and hasattr(flt, "detection_mask")

    def _detect(self, image: np.ndarray, corners: Corners | None) -> tuple[Keypoints, int]:
        """(keypoints, how many were left out as repeated texture)."""
        mask = None
        if self._uses_detection_mask():
            flt = self.keypoint_filter
            mask = validate_detection_mask(
                flt, call_filter(flt, "detection_mask", image), image.shape
            )
        lo, hi, _, _ = cv2.minMaxLoc(image)
        if hi - lo < 2:  # blank frame: nothing to detect (minMaxLoc: 10x cheaper than std)
            return Keypoints.empty(), 0
        found = corners.found if corners is not None else None
        return self._extractor.detect_distinct(image, mask, found)

    def _filter(self, image: np.ndarray, kps: Keypoints):
        """(kept keypoints, the filter's stats, the (N,) keep mask or None without a filter)."""
        flt = self.keypoint_filter
        if flt is None:
            return kps, None, None
        keep = call_filter(flt, "keep", image, kps.points_xy, kps.sizes)
        keep = validate_keep_mask(flt, keep, len(kps))
        stats = validate_stats(flt, call_filter(flt, "stats")) if hasattr(flt, "stats") else None
        return kps.subset(keep), stats, keep


class _Prepares(Protocol):
    def corners(self, frame: Frame) -> Corners | None: ...

    def prepare(self, frame: Frame, corners: Corners | None = None) -> PreparedFrame: ...


def prepared_frames(
    front: _Prepares,
    read: Callable[[int], Frame],
    indices: Iterable[int],
    threaded: bool = True,
    ahead: int = 3,
) -> Iterator[tuple[int, PreparedFrame | DatasetError]]:
    """``(index, front.prepare(read(index)))`` for each index, in order.

    ``front`` is a :class:`FrontEnd` or anything with its ``corners``/``prepare`` (the
    odometry). With ``threaded``, two worker threads run up to ``ahead`` frames in front of the
    caller: one decodes the images and finds ORB's candidate corners, one selects, describes and
    filters them, while the caller tracks the current frame. OpenCV's decoding and ORB
    detection release the GIL, so on two cores most of the front end runs beside the tracking.
    Each worker handles its frames one at a time and in order, so the results are those of the
    plain loop (tested). A frame that cannot be read yields its :class:`DatasetError` in place
    of a prepared frame; any other error is raised when its frame's turn comes. Close the
    iterator (``contextlib.closing``) to stop the workers early.
    """

    def timed_read(index: int, corners: bool = False):
        t0 = time.perf_counter()
        try:
            frame = read(index)
        except DatasetError as exc:
            return exc, ms_since(t0), None
        read_ms = ms_since(t0)
        return frame, read_ms, front.corners(frame) if corners else None

    def prepare(index: int, got: tuple[Frame | DatasetError, float, Corners | None]):
        frame, read_ms, corners = got
        if isinstance(frame, DatasetError):
            return index, frame
        return index, dataclasses.replace(front.prepare(frame, corners), read_ms=read_ms)

    todo = iter(indices)
    if not threaded:
        for index in todo:
            yield prepare(index, timed_read(index))
        return
    readers = ThreadPoolExecutor(1, thread_name_prefix="pyvslam-read")
    detectors = ThreadPoolExecutor(1, thread_name_prefix="pyvslam-detect")

    def submit(index: int) -> Future:
        reading = readers.submit(timed_read, index, True)
        return detectors.submit(lambda: prepare(index, reading.result()))

    try:
        pending = deque(submit(i) for i in itertools.islice(todo, max(ahead, 1)))
        while pending:
            done = pending.popleft().result()
            following = next(todo, None)
            if following is not None:
                pending.append(submit(following))
            yield done
    finally:
        detectors.shutdown(wait=True, cancel_futures=True)
        readers.shutdown(wait=True, cancel_futures=True)


def _dropped(flt, image: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xy, class) of the keypoints a filter dropped; class -1 where it has no ``classify``."""
    if hasattr(flt, "classify") and len(xy):
        return xy, np.asarray(flt.classify(image, xy), np.int64)
    return xy, np.full(len(xy), -1, np.int64)


def ms_since(t0: float) -> float:
    """Milliseconds since ``t0`` (a ``time.perf_counter()`` reading)."""
    return (time.perf_counter() - t0) * 1000.0
