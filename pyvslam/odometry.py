"""VisualOdometry: per frame, front end -> tracking -> local mapping; the parts wired together.

The parts, each in its own module:

- :class:`~pyvslam.frontend.pipeline.FrontEnd`: detect, filter, undistort (no map access);
- :class:`~pyvslam.frontend.tracker.Tracker`: the pose of one frame against the local map;
- :class:`~pyvslam.mapping.local_mapper.LocalMapper`: keyframe insertion, triangulation,
  culling and the (deferred) local bundle adjustment;
- :func:`~pyvslam.frontend.initializer.initialize_two_view`: the first map.

This class keeps what happens between them: the motion model, the keyframe decision, the loss
and reinitialization policy, and the record of every frame's pose. One call of
:meth:`VisualOdometry.process` per frame. Every expected failure (a black frame, too few
features, tracking lost) becomes a :class:`~pyvslam.types.TrackState` in the returned
:class:`FrameResult` and a count in ``counts``; only program errors (a filter returning a wrong
mask) raise. Non-keyframe poses are stored relative to their reference keyframe, so bundle
adjustment corrections carry over to them in :meth:`VisualOdometry.trajectory`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Self

import numpy as np

from .atlas import Atlas, PoseRecord
from .camera import Camera
from .config import VOConfig, check_camera_fits, check_seed
from .config import resolve as resolve_config
from .errors import DatasetError, UsageError
from .frontend.motion import MotionModel
from .frontend.pipeline import Corners, FrontEnd, PreparedFrame, ms_since, prepared_frames
from .frontend.rotation import PreviousFrame
from .frontend.shutter import RollingShutter
from .frontend.tracker import Tracker, TrackResult
from .geometry import invert
from .initialization import MapInitializer, NewMap, velocity_of
from .mapping.keyframes import need_keyframe, reference_tracked
from .mapping.local_mapper import LocalMapper
from .mapping.map import Keyframe, Map, local_point_ids
from .types import Frame, KeypointDetail, Keypoints, TrackState, Trajectory

__all__ = [
    "STAGES",
    "Corners",
    "FrameResult",
    "PoseRecord",
    "PreparedFrame",
    "VisualOdometry",
    "prepared_frames",
]

log = logging.getLogger(__name__)

STAGES = ("detect", "filter", "track", "map", "ba")
# what VisualOdometry.counts holds besides the frames per state
EVENTS = ("relocalizations", "reinitializations", "loops", "merges", "culled_keyframes")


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
    detail: KeypointDetail | None = None  # only with VisualOdometry(record_keypoints=True)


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
        record_keypoints: fill :attr:`FrameResult.detail` (for the viewer; costs a little).
    """

    def __init__(
        self,
        camera: Camera,
        config: VOConfig | dict | str | None = None,
        keypoint_filter=None,
        seed: int = 0,
        record_keypoints: bool = False,
    ) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a pyvslam.camera.Camera, got {type(camera).__name__}")
        self.camera = camera
        self.record_keypoints = record_keypoints
        self._last_track: TrackResult | None = None  # record_keypoints: this frame's
        self.config = resolve_config(config)  # the same kinds of config run() accepts
        check_camera_fits(camera, self.config)
        self.seed = check_seed(seed)
        self._last_time, self._last_index = None, -1  # of the last frame: time runs forward
        self._finished = False
        self.K = camera.K
        self.front_end = FrontEnd(camera, self.config.features, keypoint_filter, record_keypoints)
        self.keypoint_filter = keypoint_filter  # asked on every frame, by the front end
        size, scale = (camera.width, camera.height), self.config.features.scale_factor
        self._tracker = Tracker(self.config.tracking, self.K, size, scale, seed)
        self.mapper = LocalMapper(self.K, self.config, _helper_for(self.config))
        self._starter = MapInitializer(self.K, self.config, seed)
        self.map: Map | None = None
        self.atlas = Atlas(self.K, self.config, size, seed)  # every map; its breaks, loops, merges
        a = self.atlas
        self.breaks, self.loops, self.merges, self.losses = a.breaks, a.loops, a.merges, a.losses
        self.counts: dict[str, int] = dict.fromkeys([s.name for s in TrackState] + [*EVENTS], 0)
        self._poses = self.atlas.poses
        self.motion = MotionModel()
        self._last_ids = np.zeros(0, np.int64)  # the points the last frame tracked
        self._ref_kf: Keyframe | None = None
        # frames since the last keyframe; frames lost, and of them those tried and not posed;
        # frames in a row posed by their turn alone (tracking.bridge_frames)
        self._frames_since_kf, self._lost, self._tries, self._bridged = 0, 0, 0, 0
        self._shutter = RollingShutter.of(camera, self.config.tracking, seed)  # None: global

    def _record_detail(self, prep: PreparedFrame, is_keyframe: bool) -> KeypointDetail | None:
        if not self.record_keypoints:
            return None
        return keypoint_detail(prep, self._last_track, self._poses.keyframes if is_keyframe else [])

    # ---- per frame ----------------------------------------------------------------------
    def corners(self, frame: Frame) -> Corners | None:
        """ORB's candidate corners of a frame (:meth:`FrontEnd.corners`)."""
        return self.front_end.corners(frame)

    def prepare(self, frame: Frame, corners: Corners | None = None) -> PreparedFrame:
        """The front end of one frame: detect, filter, undistort (:meth:`FrontEnd.prepare`)."""
        return self.front_end.prepare(frame, corners)

    def process(self, frame: Frame | PreparedFrame) -> FrameResult:
        """Estimate the pose of one frame; never raises for an expected per-frame failure.

        ``frame`` is a :class:`~pyvslam.types.Frame`, or what :meth:`prepare` made of it.
        """
        plain = frame.frame if isinstance(frame, PreparedFrame) else frame
        check_frame(plain, self.camera, self._last_time, self._finished)  # the public boundary
        prep = frame if isinstance(frame, PreparedFrame) else self.prepare(frame)
        frame, kps, uv = prep.frame, prep.keypoints, prep.uv
        timings = dict.fromkeys(STAGES, 0.0)
        if self._shutter is not None:  # rolling: as the centre row saw them (frontend.shutter)
            t0, turn = time.perf_counter(), self.motion.velocity if self.map is not None else None
            uv = self._shutter.undo(frame.index, frame.timestamp, kps, uv, turn)
            timings["track"] = ms_since(t0)  # finding the turn is tracking's work
        self._last_time, self._last_index = frame.timestamp, frame.index
        timings["detect"], timings["filter"] = prep.detect_ms, prep.filter_ms
        self._last_track = None
        if len(kps) < self.config.features.min_keypoints:
            out = _Outcome(TrackState.NOT_INITIALIZED if self.map is None else TrackState.LOST)
            if self.map is not None:
                self._lost += 1
        elif self.map is None:
            t0 = time.perf_counter()
            out = self._initialize(frame, kps, uv)
            timings["map"] = ms_since(t0)
        else:
            out = self._track(frame, kps, uv, timings)
        self.counts[out.state.name] += 1
        n_points = self.map.n_points if self.map is not None else 0
        return _frame_result(
            prep, out, timings, n_points, self._record_detail(prep, out.is_keyframe)
        )

    # ---- initialization -----------------------------------------------------------------
    def _initialize(self, frame: Frame, kps: Keypoints, uv: np.ndarray) -> _Outcome:
        first_id = self._poses.keyframes[-1].id + 1 if self._poses.keyframes else 0
        new = self._starter.add(frame, kps, uv, first_id)
        if not isinstance(new, NewMap):
            state = TrackState.NOT_INITIALIZED if not self._poses.keyframes else TrackState.LOST
            return _Outcome(state, n_matches=new)
        kf1, kf2 = new.first, new.second
        self.map, self._last_ids = new.map, kf2.point_ids.copy()  # as matched, before BA
        self.atlas.add_map(new.map)
        self.mapper.adjust_first_map(new.map)
        for kf in (kf1, kf2):
            self._poses.add_keyframe(kf)
            self.atlas.index(kf, new.map)
        self.motion.start(kf2.T_cam_world, velocity_of(new))
        self._ref_kf, self._frames_since_kf, self._lost, self._tries = kf2, 0, 0, 0
        state = TrackState.OK if not self.breaks else TrackState.REINITIALIZED
        return _Outcome(state, kf2.T_world_cam.copy(), new.n_matches, new.n_inliers, True)

    # ---- tracking -----------------------------------------------------------------------
    def _track(self, frame: Frame, kps: Keypoints, uv: np.ndarray, timings: dict) -> _Outcome:
        the_map, t0 = self.map, time.perf_counter()
        if due := self.mapper.due(frame.timestamp):  # the last window, optimized meanwhile
            self._write_pending()
        moved = self.atlas.land(frame.index, self._apply_last_window, self._ref_kf)
        if moved is not None:  # a loop's global bundle adjustment: the last pose follows
            self.motion.moved(self.motion.T_cw_last @ invert(moved))
        merge_ms = ms_since(t0) if due or moved is not None else 0.0
        t0 = time.perf_counter()
        res = self._last_track = self._track_pose(the_map, kps, uv)
        timings["track"] += ms_since(t0)
        if res.T_cam_world is None:
            return self._on_lost(frame, kps, uv, res)
        found_again = self._lost > 0 or res.relocalized  # after a loss, or at an old place
        state = TrackState.RELOCALIZED if found_again else TrackState.OK
        state = TrackState.BRIDGED if res.bridged else state  # the map out of view
        self._bridged = self._bridged + 1 if res.bridged else 0
        T_cw = res.T_cam_world
        if found_again:
            self.counts["relocalizations"] += 1
            self.atlas.end_loss(frame.index, "relocalized", self._lost)
            if self.config.mapping.relocalized_pause_frames:
                self._frames_since_kf = -1 - self.config.mapping.relocalized_pause_frames
        # a PnP fallback's motion too: the latest motion is the best prediction (ORB-SLAM)
        self.motion.tracked(T_cw, PreviousFrame(uv, kps.descriptors, T_cw), not found_again)
        self._last_ids, self._lost, self._tries = res.point_ids, 0, 0
        self._frames_since_kf += 1
        t0 = time.perf_counter()
        min_obs = self.config.mapping.keyframe_ref_min_obs if len(the_map.keyframes) > 2 else 2
        n_ref = reference_tracked(the_map, self._ref_kf, min_obs)
        is_kf = not res.bridged and need_keyframe(
            res.n_inliers, n_ref, self._frames_since_kf, self.config.mapping
        )
        T_wc = invert(T_cw)
        if is_kf:
            kf = self.mapper.insert_keyframe(
                the_map, frame.index, frame.timestamp, T_wc, kps, uv, res.point_ids, timings
            )
            self._poses.add_keyframe(kf)
            self.counts["culled_keyframes"] += self._poses.reparent(self.mapper.culled, the_map)
            self.motion.T_cw_last, self._last_ids = kf.T_cam_world, kf.point_ids
            self._ref_kf, self._frames_since_kf = kf, 0
            fix = self.atlas.recognize(kf, the_map, frame.index, self._apply_last_window)
            if fix is not None:  # a loop closed or maps merged: the map moved, the motion too
                self.counts[fix.kind + "s"] += 1
                self.motion.moved(kf.T_cam_world, fix.scale)
                T_wc = kf.T_world_cam.copy()
        else:
            self._poses.add_frame(frame.timestamp, self._ref_kf, T_wc)
        timings["map"] = ms_since(t0) - timings["ba"]
        timings["ba"] += merge_ms
        return _Outcome(state, T_wc, res.n_matches, res.n_inliers, is_kf)

    def _track_pose(self, the_map: Map, kps: Keypoints, uv: np.ndarray) -> TrackResult:
        """The frame's pose: the motion model and a projection search against the local map,
        else (a stop, a frozen frame, a lost camera) PnP against recent keyframes' points."""
        cfg = self.config
        local = local_point_ids(the_map, cfg.mapping.local_keyframes, also=self._last_ids)
        T_pred, points = self.motion.predict(self._lost), the_map.points(local)
        previous, lost = self.motion.previous, self._lost > 0
        res = self._tracker.track(points, uv, kps.descriptors, kps.octaves, T_pred, previous, lost)
        the_map.count_tracking(res.visible_ids, res.found_ids)
        if res.T_cam_world is None:
            recent = local_point_ids(the_map, cfg.tracking.relocalize_keyframes)
            res = self._tracker.relocalize(the_map.points(recent), uv, kps.descriptors, kps.octaves)
            the_map.count_tracking(res.visible_ids, res.found_ids)
        if res.T_cam_world is None:  # the keyframes of the whole map it looks like
            res = self.atlas.relocalize(self._tracker, the_map, kps, uv) or res
        bridge = not self._lost and self._bridged < cfg.tracking.bridge_frames
        if res.T_cam_world is None and bridge:  # a turn away from the map: from the frame before
            res = self._tracker.bridge(self.motion.previous, uv, kps.descriptors) or res
        return res

    def finish(self) -> None:
        """Write the last deferred window into the map (``backend.deferred_s``): call after the
        last frame, before reading the trajectory; no frame may follow. Nothing to do otherwise."""
        if self._lost and not self._finished:  # lost to the end: that loss is recorded too
            self.atlas.end_loss(self._last_index + 1, "sequence ended", self._lost)
        self._finished = True
        self._apply_last_window()
        self.atlas.land(math.inf, self._apply_last_window)

    def _apply_last_window(self) -> None:
        if self.mapper.pending and self.map is not None:
            self._write_pending()

    def _write_pending(self) -> None:  # the last pose follows the window's correction
        T_wc = self.mapper.write_pending(self.map, invert(self.motion.T_cw_last))
        self.motion.T_cw_last = invert(T_wc)

    def close(self) -> None:
        """Write what is pending, let go of the helper processes (``with`` calls it at the end)."""
        self.finish()
        self.mapper.close()
        self.atlas.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_lost(self, frame: Frame, kps: Keypoints, uv: np.ndarray, res: TrackResult) -> _Outcome:
        self._lost, self._tries = self._lost + 1, self._tries + 1  # a black frame is no try
        if self._tries > self.config.tracking.lost_frames_before_reinit:
            self.counts["reinitializations"] += 1
            self.atlas.start_over(frame.index, self._lost - 1)
            self._apply_last_window()  # the old map's last window, before the map is let go
            self.atlas.land(math.inf, self._apply_last_window)
            self._starter.anchor = invert(self.motion.T_cw_last)
            self._starter.reset()
            self.map, self._lost, self._tries = None, 0, 0
            self._initialize(frame, kps, uv)
        return _Outcome(TrackState.LOST, None, res.n_matches, res.n_inliers)

    # ---- results ------------------------------------------------------------------------
    def trajectory(self) -> Trajectory:
        """Every posed frame with its final estimate, in time order (:class:`PoseRecord`)."""
        return self._poses.trajectory()

    def keyframe_trajectory(self) -> Trajectory:
        """The poses of all keyframes, in time order."""
        return self._poses.keyframe_trajectory()

    def map_points(self) -> np.ndarray:
        """(N, 3) float64 world points of the current map."""
        return np.zeros((0, 3)) if self.map is None else self.map.xyz[self.map.point_ids()].copy()

    def surviving_points(self) -> np.ndarray:
        """(N, 3) float64 every point never culled: this map's, old keyframes', lost maps'."""
        return self.atlas.surviving_points()


def _frame_result(
    prep: PreparedFrame, out: _Outcome, timings: dict, n_map_points: int, detail
) -> FrameResult:
    """What :meth:`VisualOdometry.process` tells of one frame."""
    return FrameResult(
        index=prep.frame.index,
        timestamp=prep.frame.timestamp,
        state=out.state,
        T_world_cam=out.T_world_cam,
        n_keypoints=prep.n_detected,
        n_kept=len(prep.keypoints),
        n_repeated=prep.n_repeated,
        n_matches=out.n_matches,
        n_inliers=out.n_inliers,
        n_map_points=n_map_points,
        is_keyframe=out.is_keyframe,
        timings_ms=timings,
        filter_stats=prep.filter_stats,
        detail=detail,
    )


def _helper_for(config: VOConfig):
    """The getter of the helper process bundle adjustment runs in, or None (in-process)."""
    from .backend.helper import helper_pays, shared_helper

    return shared_helper if helper_pays(config) else None  # started on the first window


def keypoint_detail(prep: PreparedFrame, track: TrackResult | None, kfs: list) -> KeypointDetail:
    """The fate of each kept keypoint of a frame: inlier or outlier of the tracking, or the
    observer of a point triangulated at its keyframe (the last of ``kfs`` if it is this frame's)."""
    new_kf = kfs[-1] if kfs and kfs[-1].frame_index == prep.frame.index else None
    fate = np.zeros(len(prep.keypoints), np.uint8)
    if track is not None:
        fate[track.outlier_idx] = 2
        fate[track.point_ids >= 0] = 1
    if new_kf is not None and new_kf.point_ids is not None:
        fate[(new_kf.point_ids >= 0) & (fate != 1)] = 3  # triangulated at this keyframe
    if prep.dropped is not None:
        xy, cls = prep.dropped
    else:
        xy, cls = np.zeros((0, 2), np.float32), np.zeros(0, np.int64)
    return KeypointDetail(prep.keypoints.points_xy, fate, xy, cls)


def check_frame(frame: Frame, camera: Camera, last_time: float | None, finished: bool) -> None:
    """A clear error for a frame :meth:`VisualOdometry.process` cannot use."""
    if finished:
        raise UsageError("process() after finish(): start a new VisualOdometry for more frames")
    if not isinstance(frame, Frame):
        raise TypeError(f"process() takes a Frame or a PreparedFrame, got {type(frame).__name__}")
    image, expected = frame.image, (camera.height, camera.width)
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
    if not np.isfinite(t) or (last_time is not None and t < last_time):
        raise DatasetError(
            f"frame {frame.index}: timestamp {t} must be finite and not before "
            f"the previous frame's ({last_time})"
        )
