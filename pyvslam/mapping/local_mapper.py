"""Local mapping: what happens to the map when the tracker makes a keyframe.

ORB-SLAM's local-mapping thread, in this process and at fixed points of the frame sequence: a
new keyframe gets new points triangulated against earlier keyframes, young points that tracking
rarely finds are culled, old keyframes give up their observations, and a local bundle
adjustment refines the keyframes around the new one and their points.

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
from .keyframes import cull_recent_points, triangulation_partners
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

    @property
    def helper(self):
        """The helper process's handle, started on first use (None: in this process)."""
        if self._helper is None and self._helper_getter is not None:
            self._helper = self._helper_getter()
        return self._helper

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
            self._write(the_map, window, solve_window(window, self.helper))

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
        the_map.release_old_keyframes(cfg.keep_keyframes)
        backend = self.config.backend
        if backend.enabled and n_before % max(backend.every_keyframes, 1) == 0:
            t0 = time.perf_counter()
            window = self._window(the_map)
            if window is None:
                pass
            elif backend.deferred_s > 0:
                helper = self.helper
                ticket = helper.submit(window.problem, **window.options) if helper else None
                self._pending = (window, ticket, kf)
            else:
                self._write(the_map, window, solve_window(window, self.helper))
            timings["ba"] += _ms(t0)
        return kf

    def write_pending(self, the_map: Map, T_world_cam: np.ndarray) -> np.ndarray:
        """Write the deferred window into the map; ``T_world_cam``, a pose tracked against the
        map as it was, follows the correction of the window's newest keyframe (returned)."""
        window, ticket, newest = self._pending
        self._pending = None
        helper = self._helper
        res = helper.collect(ticket) if helper is not None and ticket is not None else None
        if res is None:  # no helper took it, or it failed: the same optimization, here
            res = solve_window(window)
        before = newest.T_world_cam.copy()
        self._write(the_map, window, res)
        return newest.T_world_cam @ invert(before) @ T_world_cam

    def _write(self, the_map: Map, window: Window, res) -> None:
        stats = apply_window(the_map, window, res)
        self.windows += 1
        log.debug("local BA: %s", stats)

    def _window(self, the_map: Map, n_fixed: int | None = None) -> Window | None:
        """The local window of the map's newest keyframe: the last ``window_size`` keyframes
        holding data, the oldest ``n_fixed`` of them (default ``fixed_keyframes``) fixed."""
        backend = self.config.backend
        kfs = the_map.recent_keyframes(backend.window_size)
        if len(kfs) < 2:
            return None
        n_fixed = min(backend.fixed_keyframes if n_fixed is None else n_fixed, len(kfs) - 1)
        fixed = np.arange(len(kfs)) < n_fixed
        return build_window(
            kfs,
            fixed,
            the_map.xyz,
            the_map.generation,
            self.K,
            backend,
            self.config.features.scale_factor,
        )


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0
