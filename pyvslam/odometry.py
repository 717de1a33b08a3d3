"""VisualOdometry: per frame, detect -> filter -> track -> map -> local bundle adjustment.

Detection leaves out the keypoints of repeated texture (a near-identical twin close by, see
:meth:`~pyvslam.frontend.features.OrbExtractor.detect_distinct`), in filtered and unfiltered
runs alike; the filter sees the keypoints detection returns.

One call of :meth:`VisualOdometry.process` per frame. Every expected failure (a black frame,
too few features, tracking lost) becomes a :class:`~pyvslam.types.TrackState` in the returned
:class:`FrameResult` and a count in ``counts``; only program errors (a filter returning a wrong
mask) raise. Non-keyframe poses are stored relative to their reference keyframe, so bundle
adjustment corrections carry over to them in :meth:`VisualOdometry.trajectory`.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from .backend.window import (
    Window,
    apply_window,
    build_window,
    local_bundle_adjustment,
    solve_window,
)
from .camera import Camera
from .config import VOConfig, check_camera_fits, check_seed
from .config import resolve as resolve_config
from .errors import DatasetError, UsageError
from .filters import (
    KeypointFilter,
    call_filter,
    validate_detection_mask,
    validate_keep_mask,
    validate_stats,
)
from .frontend.features import OrbExtractor
from .frontend.initializer import TwoViewResult, initialize_two_view
from .frontend.matching import match_brute_force
from .frontend.pose import orthonormalize
from .frontend.tracker import Tracker
from .mapping.keyframes import (
    cull_recent_points,
    need_keyframe,
    reference_tracked,
    triangulation_partners,
)
from .mapping.map import Keyframe, Map, invert
from .mapping.triangulation import triangulate_pair
from .types import Frame, Keypoints, TrackState, Trajectory

log = logging.getLogger(__name__)

STAGES = ("detect", "filter", "track", "map", "ba")


@dataclass(frozen=True)
class FrameResult:
    """What happened to one frame (see the module docstring for the states)."""

    index: int
    timestamp: float
    state: TrackState
    T_world_cam: np.ndarray | None  # (4, 4) at the time the frame was processed
    n_keypoints: int  # detected, before the filter
    n_kept: int  # after the filter
    n_repeated: int  # detected on repeated texture, left out before the filter
    n_matches: int
    n_inliers: int
    n_map_points: int
    is_keyframe: bool
    timings_ms: dict[str, float]  # keys: detect, filter, track, map, ba
    filter_stats: dict | None


@dataclass(frozen=True)
class Corners:
    """ORB's candidate corners of one frame (:meth:`VisualOdometry.corners`)."""

    found: tuple[list, np.ndarray]  # (cv2.KeyPoint list, (N, 2) positions)
    ms: float  # time taken, counted in the frame's detect time


@dataclass(frozen=True)
class PreparedFrame:
    """One frame after the front end (:meth:`VisualOdometry.prepare`), ready for tracking."""

    frame: Frame
    keypoints: Keypoints  # after the filter
    uv: np.ndarray  # (N, 2) undistorted pixel coordinates of the keypoints
    n_detected: int  # before the filter (repeated texture already left out)
    n_repeated: int  # left out as repeated texture (OrbExtractor.detect_distinct)
    filter_stats: dict | None
    detect_ms: float
    filter_ms: float
    read_ms: float = 0.0  # set by prepared_frames: decoding the image


@dataclass
class _Pending:
    """The first view of a two-view initialization."""

    index: int
    timestamp: float
    keypoints: Keypoints
    uv: np.ndarray


@dataclass
class _Outcome:
    state: TrackState
    T_world_cam: np.ndarray | None = None
    n_matches: int = 0
    n_inliers: int = 0
    is_keyframe: bool = False


class VisualOdometry:
    """Monocular ORB visual odometry with a keypoint-filter hook.

    Args:
        camera: intrinsics of the sequence.
        config: all settings: a VOConfig, a dict of overrides, a preset name or a YAML path
            (defaults when None), as :func:`pyvslam.run` takes them.
        keypoint_filter: called on every frame after detection, before matching.
        seed: picks the order of the RANSAC samples (initialization, PnP), so runs with different
            seeds differ the way RANSAC runs do, and the same seed repeats a run bit for bit.
    """

    def __init__(
        self,
        camera: Camera,
        config: VOConfig | dict | str | None = None,
        keypoint_filter: KeypointFilter | None = None,
        seed: int = 0,
    ) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a pyvslam.camera.Camera, got {type(camera).__name__}")
        self.camera = camera
        self.config = resolve_config(config)  # the same kinds of config run() accepts
        check_camera_fits(camera, self.config)
        self.keypoint_filter = keypoint_filter
        self.seed = check_seed(seed)
        self._last_time: float | None = None  # of the last frame processed: time runs forward
        self._finished = False
        self.K = camera.K
        self._extractor = OrbExtractor(self.config.features)
        self._corner_extractor = OrbExtractor(self.config.features)  # for the reading thread
        self._tracker = Tracker(
            self.config.tracking,
            self.K,
            (camera.width, camera.height),
            self.config.features.scale_factor,
            seed,
        )
        self.map: Map | None = None
        self.breaks: list[dict] = []
        self.counts: dict[str, int] = {s.name: 0 for s in TrackState}
        self.counts.update(relocalizations=0, reinitializations=0)
        self._pending: _Pending | None = None
        self._keyframes: list[Keyframe] = []  # every keyframe of every map, in order
        self._records: list[tuple[float, Keyframe, np.ndarray]] = []  # (t, ref kf, T_kf_cam)
        self._T_cw_last: np.ndarray | None = None
        self._velocity: np.ndarray | None = None  # T_cam_now_cam_prev, per frame
        self._last_ids = np.zeros(0, np.int64)
        self._ref_kf: Keyframe | None = None
        self._frames_since_kf = 0
        self._lost = 0
        self._anchor: np.ndarray | None = None  # where a new map starts after a loss
        self._ba_helper = None  # the process bundle adjustment runs in (backend.helper)
        # backend.deferred_s: the window being optimized (window, helper ticket or None)
        self._pending_ba: tuple[Window, int | None] | None = None
        if self.config.backend.helper_process and self.config.features.frontend_thread:
            from .backend.helper import shared_helper

            self._ba_helper = shared_helper()  # starts in the background, ready in ~0.3 s

    # ---- per frame ----------------------------------------------------------------------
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
        return Corners(found, _ms(t0))

    def prepare(self, frame: Frame, corners: Corners | None = None) -> PreparedFrame:
        """The front end of one frame: detect, filter, undistort.

        It reads only the image (and the filter's own state), never the map, so
        :func:`prepared_frames` can run it in a worker thread a frame or two ahead of
        :meth:`process`; called in frame order, it gives the same result in any thread.
        ``corners`` is what :meth:`corners` found for this frame, if it ran already.
        """
        flt = self.keypoint_filter
        if flt is not None and hasattr(flt, "on_frame"):
            call_filter(flt, "on_frame", frame.index, frame.timestamp)  # it must know which frame
        t0 = time.perf_counter()
        kps, n_repeated = self._detect(frame.image, corners)
        detect_ms = _ms(t0) + (corners.ms if corners is not None else 0.0)
        n_detected = len(kps)
        t0 = time.perf_counter()
        kps, stats = self._filter(frame.image, kps)
        filter_ms = _ms(t0)
        uv = self.camera.undistort_points(kps.points_xy)
        return PreparedFrame(frame, kps, uv, n_detected, n_repeated, stats, detect_ms, filter_ms)

    def process(self, frame: Frame | PreparedFrame) -> FrameResult:
        """Estimate the pose of one frame; never raises for an expected per-frame failure.

        ``frame`` is a :class:`~pyvslam.types.Frame`, or what :meth:`prepare` made of it.
        """
        self._check_input(frame.frame if isinstance(frame, PreparedFrame) else frame)
        prep = frame if isinstance(frame, PreparedFrame) else self.prepare(frame)
        frame, kps, uv = prep.frame, prep.keypoints, prep.uv
        self._last_time = frame.timestamp
        timings = dict.fromkeys(STAGES, 0.0)
        timings["detect"], timings["filter"] = prep.detect_ms, prep.filter_ms
        if len(kps) < self.config.features.min_keypoints:
            out = _Outcome(TrackState.NOT_INITIALIZED if self.map is None else TrackState.LOST)
            if self.map is not None:
                self._mark_lost()
        elif self.map is None:
            t0 = time.perf_counter()
            out = self._initialize(frame, kps, uv)
            timings["map"] = _ms(t0)
        else:
            out = self._track(frame, kps, uv, timings)
        self.counts[out.state.name] += 1
        return FrameResult(
            index=frame.index,
            timestamp=frame.timestamp,
            state=out.state,
            T_world_cam=out.T_world_cam,
            n_keypoints=prep.n_detected,
            n_kept=len(kps),
            n_repeated=prep.n_repeated,
            n_matches=out.n_matches,
            n_inliers=out.n_inliers,
            n_map_points=self.map.n_points if self.map is not None else 0,
            is_keyframe=out.is_keyframe,
            timings_ms=timings,
            filter_stats=prep.filter_stats,
        )

    def _check_input(self, frame: Frame) -> None:
        """A clear error for what :meth:`process` cannot use (the public boundary)."""
        if self._finished:
            raise UsageError("process() after finish(): start a new VisualOdometry for more frames")
        if not isinstance(frame, Frame):
            raise TypeError(
                f"process() takes a Frame or a PreparedFrame, got {type(frame).__name__}"
            )
        image, expected = frame.image, (self.camera.height, self.camera.width)
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != expected:
            got = (
                f"{image.dtype} {image.shape}"
                if isinstance(image, np.ndarray)
                else type(image).__name__
            )
            raise DatasetError(
                f"frame {frame.index}: expected a uint8 gray image of shape "
                f"{expected} (the camera's height, width), got {got}"
            )
        t = frame.timestamp
        if not np.isfinite(t) or (self._last_time is not None and t < self._last_time):
            raise DatasetError(
                f"frame {frame.index}: timestamp {t} must be finite and not before "
                f"the previous frame's ({self._last_time})"
            )

    def _uses_detection_mask(self) -> bool:
        flt = self.keypoint_filter
        return (
            flt is not None
            and self.config.features.use_detection_mask
            and hasattr(flt, "detection_mask")
        )

    def _detect(self, image: np.ndarray, corners: Corners | None) -> tuple[Keypoints, int]:
        """(keypoints, how many were left out as repeated texture)."""
        mask = None
        if self._uses_detection_mask():
            flt = self.keypoint_filter
            mask = validate_detection_mask(flt, call_filter(flt, "detection_mask", image), image.shape)
        lo, hi, _, _ = cv2.minMaxLoc(image)
        if hi - lo < 2:  # blank frame: nothing to detect (minMaxLoc: 10x cheaper than std)
            return Keypoints.empty(), 0
        found = corners.found if corners is not None else None
        return self._extractor.detect_distinct(image, mask, found)

    def _filter(self, image: np.ndarray, kps: Keypoints) -> tuple[Keypoints, dict | None]:
        flt = self.keypoint_filter
        if flt is None:
            return kps, None
        keep = call_filter(flt, "keep", image, kps.points_xy, kps.sizes)
        keep = validate_keep_mask(flt, keep, len(kps))
        stats = validate_stats(flt, call_filter(flt, "stats")) if hasattr(flt, "stats") else None
        return kps.subset(keep), stats

    # ---- initialization -----------------------------------------------------------------
    def _initialize(self, frame: Frame, kps: Keypoints, uv: np.ndarray) -> _Outcome:
        cfg = self.config.init
        state = TrackState.NOT_INITIALIZED if not self._keyframes else TrackState.LOST
        ref = self._pending
        if ref is None or frame.index - ref.index > cfg.max_frames_apart:
            self._pending = _Pending(frame.index, frame.timestamp, kps, uv)
            return _Outcome(state)
        pairs = match_brute_force(
            ref.keypoints.descriptors,
            kps.descriptors,
            ratio=cfg.match_ratio,
            max_hamming=self.config.tracking.max_hamming,
        )
        if len(pairs) < cfg.min_matches:
            self._pending = _Pending(frame.index, frame.timestamp, kps, uv)
            return _Outcome(state, n_matches=len(pairs))
        res = initialize_two_view(ref.uv[pairs[:, 0]], uv[pairs[:, 1]], self.K, cfg, self.seed)
        if not isinstance(res, TwoViewResult):
            log.debug(
                "frame %d: initialization with frame %d rejected: %s",
                frame.index,
                ref.index,
                res.reason,
            )
            return _Outcome(state, n_matches=len(pairs))
        T_wc = self._build_map(ref, frame, kps, uv, pairs[res.match_index], res)
        first = not self.breaks
        log.info(
            "initialized (%s) on frames %d and %d with %d points",
            res.model,
            ref.index,
            frame.index,
            self.map.n_points,
        )
        return _Outcome(
            TrackState.OK if first else TrackState.REINITIALIZED,
            T_wc,
            len(pairs),
            len(res.match_index),
            True,
        )

    def _build_map(
        self,
        ref: _Pending,
        frame: Frame,
        kps: Keypoints,
        uv: np.ndarray,
        pairs: np.ndarray,
        res: TwoViewResult,
    ) -> np.ndarray:
        """Start a map from an accepted two-view result; returns the second view's T_world_cam."""
        scale = 1.0 / np.median(res.points_cam1[:, 2])  # median depth 1 in a fresh map
        anchor = self._anchor if self._anchor is not None else np.eye(4)
        T_c2c1 = res.T_cam2_cam1.copy()
        T_c2c1[:3, 3] *= scale
        X = res.points_cam1 * scale @ anchor[:3, :3].T + anchor[:3, 3]
        self.map = the_map = Map()
        ids = the_map.add_points(X, ref.keypoints.descriptors[pairs[:, 0]], 0, n_obs=0)
        pid1 = np.full(len(ref.keypoints), -1, np.int64)
        pid1[pairs[:, 0]] = ids
        pid2 = np.full(len(kps), -1, np.int64)
        pid2[pairs[:, 1]] = ids
        kf1 = the_map.add_keyframe(ref.index, ref.timestamp, anchor, ref.keypoints, ref.uv, pid1)
        kf2 = the_map.add_keyframe(
            frame.index, frame.timestamp, anchor @ invert(T_c2c1), kps, uv, pid2
        )
        if self.config.backend.enabled:
            local_bundle_adjustment(
                the_map,
                self.K,
                self.config.backend,
                self.config.features.scale_factor,
                n_fixed=1,
                helper=self._ba_helper,
            )
        self._keyframes += [kf1, kf2]
        self._records += [(ref.timestamp, kf1, np.eye(4)), (frame.timestamp, kf2, np.eye(4))]
        gap = max(frame.index - ref.index, 1)
        self._velocity = _fraction(kf2.T_cam_world @ kf1.T_world_cam, 1.0 / gap)
        self._T_cw_last = kf2.T_cam_world
        self._last_ids = pid2
        self._ref_kf, self._frames_since_kf, self._lost, self._pending = kf2, 0, 0, None
        return kf2.T_world_cam.copy()

    # ---- tracking -----------------------------------------------------------------------
    def _track(self, frame: Frame, kps: Keypoints, uv: np.ndarray, timings: dict) -> _Outcome:
        the_map = self.map
        merge_ms = 0.0
        if (
            self._pending_ba is not None
            and frame.timestamp - self._pending_ba[0].keyframes[-1].timestamp + 1e-6
            >= self.config.backend.deferred_s
        ):  # the last keyframe's window, optimized while the frames since were tracked
            t0 = time.perf_counter()
            self._T_cw_last = invert(self._finish_deferred_ba(invert(self._T_cw_last)))
            merge_ms = _ms(t0)
        t0 = time.perf_counter()
        local = the_map.local_point_ids(self.config.mapping.local_keyframes, also=self._last_ids)
        # While lost, the last velocity still says where a moving camera went (a car keeps
        # driving through a few black frames); PnP against recent keyframes is the fallback.
        T_pred = self._T_cw_last
        if self._velocity is not None:
            T_pred = np.linalg.matrix_power(self._velocity, self._lost + 1) @ self._T_cw_last
        res = self._tracker.track(the_map, local, uv, kps.descriptors, kps.octaves, T_pred)
        if res.T_cam_world is None:  # the motion model was wrong (a stop, a frozen frame)
            res = self._tracker.relocalize(
                the_map, uv, kps.descriptors, kps.octaves, self.config.tracking.relocalize_keyframes
            )
        timings["track"] = _ms(t0)
        if res.T_cam_world is None:
            return self._on_lost(frame, kps, uv, res.n_matches, res.n_inliers)
        state = TrackState.OK if self._lost == 0 else TrackState.RELOCALIZED
        if self._lost:
            self.counts["relocalizations"] += 1
        elif res.used_pnp:
            self._velocity = None  # the motion model failed here: do not extrapolate it
        T_cw = res.T_cam_world
        if self._lost == 0:
            self._velocity = orthonormalize(T_cw @ invert(self._T_cw_last))
        self._T_cw_last, self._last_ids, self._lost = T_cw, res.point_ids, 0
        self._frames_since_kf += 1
        t0 = time.perf_counter()
        min_obs = self.config.mapping.keyframe_ref_min_obs if len(the_map.keyframes) > 2 else 2
        is_kf = need_keyframe(
            res.n_inliers,
            reference_tracked(the_map, self._ref_kf, min_obs),
            self._frames_since_kf,
            self.config.mapping,
        )
        T_wc = invert(T_cw)
        if is_kf:
            kf = self._insert_keyframe(frame, kps, uv, T_wc, res.point_ids, timings)
            self._records.append((frame.timestamp, kf, np.eye(4)))
        else:
            self._records.append((frame.timestamp, self._ref_kf, self._ref_kf.T_cam_world @ T_wc))
        timings["map"] = _ms(t0) - timings["ba"]
        timings["ba"] += merge_ms
        return _Outcome(state, T_wc, res.n_matches, res.n_inliers, is_kf)

    def _insert_keyframe(
        self,
        frame: Frame,
        kps: Keypoints,
        uv: np.ndarray,
        T_wc: np.ndarray,
        point_ids: np.ndarray,
        timings: dict,
    ) -> Keyframe:
        cfg = self.config.mapping
        the_map = self.map
        if self._pending_ba is not None:  # the last keyframe's window, optimized meanwhile
            t0 = time.perf_counter()
            T_wc = self._finish_deferred_ba(T_wc)
            # this frame was tracked before the window's outliers went: some points it matched
            # may have died with them (and their ids would be handed out again)
            point_ids = the_map.living(point_ids)
            timings["ba"] += _ms(t0)
        kf = the_map.add_keyframe(frame.index, frame.timestamp, T_wc, kps, uv, point_ids)
        for other in triangulation_partners(the_map, cfg.triangulation_neighbours):
            triangulate_pair(the_map, kf, other, self.K, cfg, self.config.features.scale_factor)
        cull_recent_points(the_map, kf.id, cfg)
        backend = self.config.backend
        if backend.enabled and len(self._keyframes) % max(backend.every_keyframes, 1) == 0:
            t0 = time.perf_counter()
            if backend.deferred_s > 0:
                self._start_deferred_ba()
            else:
                local_bundle_adjustment(
                    the_map,
                    self.K,
                    backend,
                    self.config.features.scale_factor,
                    helper=self._ba_helper,
                )
            timings["ba"] += _ms(t0)
            self._T_cw_last = kf.T_cam_world
        the_map.release_old_keyframes(cfg.keep_keyframes)
        self._keyframes.append(kf)
        self._last_ids = kf.point_ids
        self._ref_kf, self._frames_since_kf = kf, 0
        return kf

    def _start_deferred_ba(self) -> None:
        """Send the current window to the helper; :meth:`_finish_deferred_ba` writes its result
        into the map (optimizing it there, in-process, when no helper took it)."""
        scale = self.config.features.scale_factor
        window = build_window(self.map, self.K, self.config.backend, scale)
        if window is None:
            return
        helper = self._ba_helper
        ticket = helper.submit(window.problem, **window.options) if helper is not None else None
        self._pending_ba = (window, ticket)

    def _finish_deferred_ba(self, T_wc: np.ndarray) -> np.ndarray:
        """Write the pending window into the map; ``T_wc``, a pose tracked against the map as
        it was, follows its reference keyframe's correction (returned)."""
        window, ticket = self._pending_ba
        self._pending_ba = None
        res = self._ba_helper.collect(ticket) if ticket is not None else None
        if res is None:  # no helper took it, or it failed: the same optimization, here
            res = solve_window(window)
        before = self._ref_kf.T_world_cam.copy()  # the window's newest keyframe
        apply_window(self.map, window, res)
        return self._ref_kf.T_world_cam @ invert(before) @ T_wc

    def finish(self) -> None:
        """Write the last deferred window into the map (``backend.deferred_s``): call after the
        last frame, before reading the trajectory; no frame may follow. Nothing to do otherwise."""
        self._finished = True
        self._apply_last_window()

    def _apply_last_window(self) -> None:
        if self._pending_ba is not None and self.map is not None:
            self._T_cw_last = invert(self._finish_deferred_ba(invert(self._T_cw_last)))

    def _mark_lost(self) -> None:
        self._lost += 1

    def _on_lost(
        self, frame: Frame, kps: Keypoints, uv: np.ndarray, n_matches: int, n_inliers: int
    ) -> _Outcome:
        self._mark_lost()
        if self._lost > self.config.tracking.lost_frames_before_reinit:
            self.breaks.append(
                {"frame": frame.index, "reason": f"lost for {self._lost - 1} frames"}
            )
            self.counts["reinitializations"] += 1
            log.info(
                "frame %d: lost for %d frames, starting a new map", frame.index, self._lost - 1
            )
            self._apply_last_window()  # the old map's last window, before the map is let go
            self._anchor = invert(self._T_cw_last)
            self.map, self._pending, self._lost = None, None, 0
            self._initialize(frame, kps, uv)
        return _Outcome(TrackState.LOST, None, n_matches, n_inliers)

    # ---- results ------------------------------------------------------------------------
    def trajectory(self) -> Trajectory:
        """Every posed frame with its final estimate, in time order.

        Includes the first view of each initialization, which gets its pose (the map's origin)
        only when the second view is accepted, after its own FrameResult said NOT_INITIALIZED.
        """
        if not self._records:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        order = sorted(range(len(self._records)), key=lambda i: self._records[i][0])
        t = np.array([self._records[i][0] for i in order])
        T = np.stack([self._records[i][1].T_world_cam @ self._records[i][2] for i in order])
        return Trajectory(t, T)

    def keyframe_trajectory(self) -> Trajectory:
        """The poses of all keyframes, in time order."""
        kfs = sorted(self._keyframes, key=lambda kf: kf.timestamp)
        if not kfs:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(
            np.array([kf.timestamp for kf in kfs]), np.stack([kf.T_world_cam for kf in kfs])
        )

    def map_points(self) -> np.ndarray:
        """(N, 3) float64 world points of the current map."""
        if self.map is None:
            return np.zeros((0, 3))
        return self.map.xyz[self.map.point_ids()].copy()


def prepared_frames(
    vo: VisualOdometry,
    read: Callable[[int], Frame],
    indices: Iterable[int],
    threaded: bool = True,
    ahead: int = 3,
) -> Iterator[tuple[int, PreparedFrame | DatasetError]]:
    """``(index, vo.prepare(read(index)))`` for each index, in order.

    With ``threaded``, two worker threads run up to ``ahead`` frames in front of the caller:
    one decodes the images and finds ORB's candidate corners (:meth:`VisualOdometry.corners`),
    one selects, describes and filters them, while the caller tracks the current frame.
    OpenCV's decoding and ORB detection release the GIL, so on two cores most of the front end
    runs beside the tracking. Each worker handles its frames one at a time and in
    order, so the results are those of the plain loop (tested). A frame that cannot be read
    yields its :class:`DatasetError` in place of a prepared frame; any other error is raised
    when its frame's turn comes. Close the iterator (``contextlib.closing``) to stop the
    workers early.
    """

    def timed_read(index: int, corners: bool = False):
        t0 = time.perf_counter()
        try:
            frame = read(index)
        except DatasetError as exc:
            return exc, _ms(t0), None
        read_ms = _ms(t0)
        return frame, read_ms, vo.corners(frame) if corners else None

    def prepare(index: int, got: tuple[Frame | DatasetError, float, Corners | None]):
        frame, read_ms, corners = got
        if isinstance(frame, DatasetError):
            return index, frame
        return index, dataclasses.replace(vo.prepare(frame, corners), read_ms=read_ms)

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


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


def _fraction(T: np.ndarray, f: float) -> np.ndarray:
    """The rigid motion ``T`` scaled to fraction ``f`` (rotation angle and translation)."""
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    R, _ = cv2.Rodrigues(rvec * f)
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = T[:3, 3] * f
    return out
