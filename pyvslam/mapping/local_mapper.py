"""Local mapping: what happens to the map when the tracker makes a keyframe.

ORB-SLAM's local-mapping thread, in this process and at fixed points of the frame sequence: a
new keyframe gets new points triangulated against earlier keyframes, young points that tracking
rarely finds are culled, redundant keyframes (``mapping.cull_keyframe_share``) and old ones give
up their observations, and a local bundle adjustment refines the keyframes around the new one
and their points.

The bundle adjustment can be deferred (``backend.deferred_s``): the window is built when its
keyframe arrives, optimized (in the helper process, :mod:`pyvslam.backend.helper`) while the
next frames are tracked, and written into the map before the first frame ``deferred_s`` later,
or before the next keyframe if that comes first. Between building and writing the map changes
only in its tracking counters; the window's ``generation`` check makes that a rule the map
enforces, not a habit of the caller.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..backend.window import Window, apply_window, build_window, solve_window
from ..config import VOConfig
from ..geometry import invert
from ..types import Keypoints
from .keyframes import cull_recent_points, cull_redundant_keyframes, triangulation_partners
from .map import Keyframe, Map
from .triangulation import triangulate_pair

log = logging.getLogger(__name__)


class LocalMapper:
    """Keyframe insertion, triangulation, culling and the (deferred) local bundle adjustment.

    Args:
        K: (3, 3) intrinsics of the undistorted pixels.
        config: the odometry's settings (``mapping``, ``backend``, ``features.scale_factor``).
        helper: a :func:`~pyvslam.backend.helper.shared_helper` getter, called when the first
            window is optimized (so building a mapper starts no process); None keeps bundle
            adjustment in this process. Results are the same either way, bit for bit.
    """

    def __init__(self, K: np.ndarray, config: VOConfig, helper=None) -> None:
        self.K = K
        self.config = config
        self._helper_getter = helper
        self._helper = None
        # the window being optimized: (window, helper ticket or None, its newest keyframe)
        self._pending: tuple[Window, int | None, Keyframe] | None = None
        self.windows = 0  # local bundle adjustments written
        self.culled: list[Keyframe] = []  # the keyframes the last insertion culled

    @property
    def helper(self):
        """The helper process's handle, started on first use (None: in this process)."""
        if self._helper is None and self._helper_getter is not None:
            self._helper = self._helper_getter()
            self._helper.acquire()
        return self._helper

    def close(self) -> None:
        """Let go of the helper process (it stops when no mapper of the process uses it)."""
        if self._helper is not None:
            self._helper.release()
        self._helper, self._helper_getter = None, None

    @property
    def pending(self) -> bool:
        """Whether a deferred window is out, not yet written into the map."""
        return self._pending is not None

    def due(self, timestamp: float) -> bool:
        """Whether the deferred window must be written before the frame at ``timestamp``."""
        if self._pending is None:
            return False
        newest = self._pending[2]
        return timestamp - newest.timestamp + 1e-6 >= self.config.backend.deferred_s

    # ---- a new map ----------------------------------------------------------------------
    def adjust_first_map(self, the_map: Map) -> None:
        """The two-view map's bundle adjustment (its first keyframe fixed), at once."""
        if not self.config.backend.enabled:
            return
        window = self._window(the_map, n_fixed=1)
        if window is not None:
            self._write(the_map, window, self._solve(window))

    # ---- a new keyframe -----------------------------------------------------------------
    def insert_keyframe(
        self,
        the_map: Map,
        frame_index: int,
        timestamp: float,
        T_world_cam: np.ndarray,
        keypoints: Keypoints,
        uv: np.ndarray,
        point_ids: np.ndarray,
        timings: dict,
    ) -> Keyframe:
        """Make a keyframe of a tracked frame and map around it.

        ``T_world_cam`` is the frame's pose as tracked; when a deferred window is written first,
        the keyframe is placed where that window's correction moves it. ``timings["ba"]`` gets
        the milliseconds spent on bundle adjustment.
        """
        cfg = self.config.mapping
        if self._pending is not None:  # the last keyframe's window, optimized meanwhile
            t0 = time.perf_counter()
            T_world_cam = self.write_pending(the_map, T_world_cam)
            # this frame was tracked before the window's outliers went: some points it matched
            # may have died with them
            point_ids = the_map.living(point_ids)
            timings["ba"] += _ms(t0)
        n_before = len(the_map.keyframes)
        kf = the_map.add_keyframe(frame_index, timestamp, T_world_cam, keypoints, uv, point_ids)
        for other in triangulation_partners(the_map, cfg.triangulation_neighbours):
            triangulate_pair(the_map, kf, other, self.K, cfg, self.config.features.scale_factor)
        cull_recent_points(the_map, kf.id, cfg)
        self.culled = cull_redundant_keyframes(the_map, cfg)
        the_map.release_old_keyframes(cfg.keep_keyframes)
        backend = self.config.backend
        if backend.enabled and n_before % max(backend.every_keyframes, 1) == 0:
            t0 = time.perf_counter()
            window = self._window(the_map)
            if window is not None and backend.deferred_s > 0:
                helper = self.helper
                ticket = helper.submit(window.problem, **window.options) if helper else None
                self._pending = (window, ticket, kf)
            elif window is not None:
                self._write(the_map, window, self._solve(window))
            timings["ba"] += _ms(t0)
        return kf

    def write_pending(self, the_map: Map, T_world_cam: np.ndarray) -> np.ndarray:
        """Write the deferred window into the map; ``T_world_cam``, a pose tracked against the
        map as it was, follows the correction of the window's newest keyframe (returned)."""
        window, ticket, newest = self._pending
        self._pending = None
        helper = self._helper
        timeout = self.config.backend.helper_timeout_s
        res = helper.collect(ticket, timeout) if helper is not None and ticket is not None else None
        if res is None:  # no helper took it, or it failed: the same optimization, here
            res = solve_window(window)
        before = newest.T_world_cam.copy()
        self._write(the_map, window, res)
        return newest.T_world_cam @ invert(before) @ T_world_cam

    def _solve(self, window: Window):
        return solve_window(window, self.helper, self.config.backend.helper_timeout_s)

    def _write(self, the_map: Map, window: Window, res) -> None:
        stats = apply_window(the_map, window, res)
        self.windows += 1
        log.debug("local BA: %s", stats)

    def _window(self, the_map: Map, n_fixed: int | None = None) -> Window | None:
        """The local window of the map's newest keyframe (``backend.window``).

        ``"covisibility"``, the ORB-SLAM way. Optimized: the newest keyframe and its covisible
        keyframes (at least ``backend.min_covisible`` shared points; the ``window_size - 1``
        strongest). Its points: every living point they observe. Held fixed: every other
        keyframe that observes those points, so no observation is left out for lack of a
        second view. ``"recent"``: the last ``window_size`` keyframes and all their points.
        Either way, when fewer than ``n_fixed`` (default ``fixed_keyframes``) keyframes are
        fixed, the oldest optimized ones are fixed too, for the gauge and the monocular scale.
        """
        backend = self.config.backend
        if backend.window == "recent":
            kfs = the_map.recent_keyframes(backend.window_size)
            fixed, in_window = np.zeros(len(kfs), bool), None
        else:
            kfs, fixed, in_window = _covisible_window(the_map, backend)
        wanted = backend.fixed_keyframes if n_fixed is None else n_fixed
        for i in np.flatnonzero(~fixed)[: max(wanted - int(fixed.sum()), 0)]:
            if (~fixed).sum() > 1:
                fixed[i] = True  # the oldest optimized ones, never the newest
        return build_window(
            kfs,
            fixed,
            the_map.xyz,
            the_map.generation,
            self.K,
            backend,
            self.config.features.scale_factor,
            points=in_window,
        )


def _covisible_window(the_map: Map, backend) -> tuple[list[Keyframe], np.ndarray, np.ndarray]:
    """(keyframes oldest first, (K,) fixed, (N,) bool over point ids: the window's points)."""
    data = {kf.id: kf for kf in the_map.keyframes if kf.has_data}
    newest = the_map.keyframes[-1]
    near = the_map.covisibility().neighbours(newest.id, backend.min_covisible)
    local = {newest.id, *[k for k in near if k in data][: backend.window_size - 1]}
    in_window = np.zeros(len(the_map.alive), bool)
    for k in local:
        ids = data[k].point_ids
        in_window[ids[ids >= 0]] = True
    in_window &= the_map.alive
    observers = {
        k
        for k, kf in data.items()
        if k not in local and in_window[kf.point_ids[kf.point_ids >= 0]].any()
    }
    kfs = [data[k] for k in sorted(local | observers)]
    return kfs, np.array([kf.id in observers for kf in kfs]), in_window


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0
