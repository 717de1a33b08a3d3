"""Everything pyvslam sends to rerun: the entity paths and the calls that log them.

This is the only module that imports ``rerun`` (the ``viz`` extra); the live run
(:mod:`pyvslam.viz.live`) and the replay of results folders (:mod:`pyvslam.viz.replay`) hand it
numpy arrays. Entity paths (documented in ``docs/viewer.md``), ``<run>`` being a run's label:

- ``world``: the world frame, x right, y down, z forward (the TUM/KITTI camera convention).
- ``world/ground_truth``: the ground truth, Sim(3)-aligned (LineStrips3D).
- ``world/<run>/trajectory``: the trajectory so far (LineStrips3D); ``world/<run>/keyframes``
  (Points3D); ``world/<run>/map``: every surviving map point (Points3D).
- ``world/<run>/camera``: the current pose (Transform3D); ``world/<run>/camera/image``: the
  camera (Pinhole) and the current image; ``.../image/keypoints/kept`` (Points2D, class id =
  fate code, named by ``FATES``) and ``.../image/keypoints/dropped`` (the filter's drops,
  class id = the filter's class, ``NO_CLASS`` for a filter without classes).
- ``plots/<run>/counts``: per-frame counts, one series per name of ``COUNTS``;
  ``plots/<run>/ms``: milliseconds per stage (``STAGES``); ``plots/<run>/state``: the
  :class:`~pyvslam.types.TrackState` value.

Time runs on the ``frame`` timeline (the frame's index in the sequence).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..odometry import STAGES
from ..types import FATES

INSTALL_HINT = 'the viewer needs rerun: pip install "pyvslam[viz]"'
TIMELINE = "frame"
FATE_COLORS = {  # RGB
    "unmatched": (150, 150, 150),
    "inlier": (40, 200, 60),
    "outlier": (230, 50, 40),
    "new": (40, 140, 255),
}
DROPPED_COLOR = (255, 170, 0)
NO_CLASS = 255  # the class id of a drop by a filter without classes
COUNTS = ("keypoints", "kept", "dropped", "repeated", "matches", "inliers", "map_points")
GROUND_TRUTH = "world/ground_truth"


def run_path(run: str, part: str = "") -> str:
    """``world/<run>[/part]``: where one run's 3-D entities live."""
    return f"world/{run}" + (f"/{part}" if part else "")


def plot_path(run: str, name: str) -> str:
    """``plots/<run>/<name>``: one per-frame scalar of a run."""
    return f"plots/{run}/{name}"


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise ConfigError(INSTALL_HINT) from None
    return rr


class Recording:
    """One rerun recording: spawned in a viewer, written to an ``.rrd`` file, or both.

    Args:
        runs: the run labels shown side by side (they set the default layout).
        spawn: start a rerun viewer and stream to it.
        rrd: write the recording to this file.
    """

    def __init__(self, runs: list[str], *, spawn: bool = False, rrd: str | Path | None = None):
        if not spawn and rrd is None:
            raise ConfigError("a recording needs a viewer (spawn) or an .rrd file")
        rr = self.rr = _rerun()
        self.stream = rr.RecordingStream("pyvslam")
        self._series: set[str] = set()
        blueprint = _blueprint(runs)
        sinks = []
        if rrd is not None:
            Path(rrd).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(rrd)))
        if spawn:
            rr.spawn(recording=self.stream, connect=False)
            sinks.append(rr.GrpcSink())
        self.stream.set_sinks(*sinks, default_blueprint=blueprint)
        self.stream.log("world", rr.ViewCoordinates.RDF, static=True)
        for run in runs:
            base = run_path(run, "camera/image/keypoints")
            fates = [
                rr.AnnotationInfo(id=c, label=name, color=FATE_COLORS[name])
                for c, name in enumerate(FATES)
            ]
            self.stream.log(f"{base}/kept", rr.AnnotationContext(fates), static=True)
            classes = [rr.AnnotationInfo(id=NO_CLASS, label="dropped", color=DROPPED_COLOR)]
            classes += [
                rr.AnnotationInfo(id=c, label=f"dropped, class {c}", color=DROPPED_COLOR)
                for c in range(17)
            ]
            self.stream.log(f"{base}/dropped", rr.AnnotationContext(classes), static=True)

    def set_frame(self, index: int) -> None:
        self.stream.set_time(TIMELINE, sequence=int(index))

    def camera(self, run: str, K: np.ndarray, size: tuple[int, int]) -> None:
        """The pinhole of ``run``'s camera; K (3, 3) pixels, size (width, height)."""
        rr = self.rr
        path = run_path(run, "camera/image")
        self.stream.log(
            path,
            rr.Pinhole(image_from_camera=K, resolution=size, image_plane_distance=0.5),
            static=True,
        )

    def pose(self, run: str, T_world_cam: np.ndarray) -> None:
        """The current camera pose (4, 4); a similarity's scale is left in the rotation block."""
        M = np.asarray(T_world_cam, np.float64)
        s = float(np.cbrt(abs(np.linalg.det(M[:3, :3])))) or 1.0
        self.stream.log(
            run_path(run, "camera"), self.rr.Transform3D(translation=M[:3, 3], mat3x3=M[:3, :3] / s)
        )

    def image(self, run: str, jpeg: bytes) -> None:
        """The current image, JPEG-encoded (the recording stays small)."""
        self.stream.log(
            run_path(run, "camera/image"),
            self.rr.EncodedImage(contents=jpeg, media_type="image/jpeg"),
        )

    def keypoints(
        self,
        run: str,
        xy: np.ndarray,
        fate: np.ndarray,
        dropped_xy: np.ndarray,
        dropped_class: np.ndarray,
    ) -> None:
        """The kept keypoints xy (N, 2) pixels, class id = fate code (N,); the filter's drops
        (M, 2) with its class (M,), -1 for none. Two entities: ``kept`` and ``dropped``."""
        rr = self.rr
        base = run_path(run, "camera/image/keypoints")
        self.stream.log(f"{base}/kept", rr.Points2D(xy, class_ids=fate, radii=2.5))
        cls = np.where(np.asarray(dropped_class) < 0, NO_CLASS, dropped_class).astype(np.uint16)
        self.stream.log(f"{base}/dropped", rr.Points2D(dropped_xy, class_ids=cls, radii=2.5))

    def path_so_far(self, run: str, positions: np.ndarray) -> None:
        """The trajectory so far, (N, 3) metres, as one line."""
        self.stream.log(
            run_path(run, "trajectory"), self.rr.LineStrips3D([positions], colors=(40, 120, 255))
        )

    def keyframes(self, run: str, positions: np.ndarray) -> None:
        self.stream.log(
            run_path(run, "keyframes"),
            self.rr.Points3D(positions, colors=(255, 200, 0), radii=0.15),
        )

    def loops(self, run: str, segments: list[np.ndarray]) -> None:
        """Each closed loop or merge as a line from the keyframe that saw the place again to
        the keyframe that had seen it, (2, 3) metres each."""
        self.stream.log(
            run_path(run, "loops"), self.rr.LineStrips3D(segments, colors=(255, 40, 40), radii=0.05)
        )

    def map_points(self, run: str, xyz: np.ndarray) -> None:
        self.stream.log(
            run_path(run, "map"), self.rr.Points3D(xyz, colors=(200, 200, 200), radii=0.03)
        )

    def ground_truth(self, positions: np.ndarray) -> None:
        """The ground truth, (N, 3) metres, already aligned; static (all time)."""
        self.stream.log(
            GROUND_TRUTH, self.rr.LineStrips3D([positions], colors=(60, 60, 60)), static=True
        )

    def scalars(self, run: str, values: dict[str, float]) -> None:
        """Per-frame numbers ``{name: value}`` (every name of COUNTS, ``state``, ``ms/<stage>``):
        ``plots/<run>/counts`` and ``plots/<run>/ms`` hold one series per name, in one call each.
        """
        rr = self.rr
        if run not in self._series:  # the series' names, once
            self._series.add(run)
            for group, names in (("counts", COUNTS), ("ms", STAGES)):
                self.stream.log(
                    plot_path(run, group), rr.SeriesLines(names=list(names)), static=True
                )
        self.stream.log(plot_path(run, "counts"), rr.Scalars([values[n] for n in COUNTS]))
        self.stream.log(plot_path(run, "ms"), rr.Scalars([values[f"ms/{n}"] for n in STAGES]))
        self.stream.log(plot_path(run, "state"), rr.Scalars(values["state"]))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()


def _blueprint(runs: list[str]):
    """One column per run: the 3-D world over its image, scalars below."""
    import rerun.blueprint as rrb

    columns = []
    for run in runs:
        columns.append(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name=f"{run}: world",
                    origin="world",
                    contents=[f"+ {GROUND_TRUTH}/**", f"+ {run_path(run)}/**"],
                ),
                rrb.Spatial2DView(name=f"{run}: image", origin=run_path(run, "camera/image")),
                rrb.TimeSeriesView(name=f"{run}: counts", origin=plot_path(run, "counts")),
                row_shares=[3, 2, 1],
            )
        )
    return rrb.Blueprint(rrb.Horizontal(*columns), collapse_panels=True)
