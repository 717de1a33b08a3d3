"""Core data types: numpy arrays in frozen dataclasses, one pose convention everywhere.

Pose convention: ``T_world_cam`` is a (4, 4) float64 rigid transform that maps points from the
camera frame to the world frame (x right, y down, z forward: the TUM and KITTI convention).
Its inverse ``T_cam_world`` maps world points into the camera. File formats are converted only
in :mod:`pyvslam.io`.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np


class TrackState(enum.IntEnum):
    """Per-frame outcome of the odometry, counted in ``run.json``."""

    NOT_INITIALIZED = 0  # still waiting for a good two-view initialization
    OK = 1  # pose estimated against the map
    LOST = 2  # no pose for this frame
    RELOCALIZED = 3  # pose recovered against an earlier keyframe after a loss
    REINITIALIZED = 4  # a new map was started after a loss (a break in the trajectory)
    SKIPPED = 5  # the frame could not be read (corrupt image); counted, not fatal
    BRIDGED = 6  # map out of view: posed by its turn from the frame before (tracking.bridge_frames)

    def __str__(self) -> str:  # an IntEnum prints its number; a person reads the name
        return self.name


@dataclass(frozen=True)
class Frame:
    """One image of a sequence.

    Attributes:
        index: position in the sequence, 0-based.
        timestamp: seconds, in the sequence's own clock (TUM: Unix time; KITTI: times.txt).
        image: (H, W) uint8 gray image.
    """

    index: int
    timestamp: float
    image: np.ndarray


@dataclass(frozen=True)
class Keypoints:
    """Keypoints of one image, all arrays sharing their length N.

    Attributes:
        points_xy: (N, 2) float32 pixel coordinates (x right, y down), as detected (distorted).
        sizes: (N,) float32 diameter of the keypoint's neighbourhood in pixels.
        octaves: (N,) int32 pyramid level the keypoint was found on.
        angles: (N,) float32 orientation in degrees.
        responses: (N,) float32 detector response.
        descriptors: (N, 32) uint8 ORB descriptors.
    """

    points_xy: np.ndarray
    sizes: np.ndarray
    octaves: np.ndarray
    angles: np.ndarray
    responses: np.ndarray
    descriptors: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.points_xy)
        for name in ("sizes", "octaves", "angles", "responses", "descriptors"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"Keypoints.{name} has {len(getattr(self, name))} rows, expected {n}"
                )

    def __len__(self) -> int:
        return len(self.points_xy)

    def subset(self, mask_or_index: np.ndarray) -> Keypoints:
        """The keypoints selected by a boolean mask or an index array."""
        return Keypoints(
            points_xy=self.points_xy[mask_or_index],
            sizes=self.sizes[mask_or_index],
            octaves=self.octaves[mask_or_index],
            angles=self.angles[mask_or_index],
            responses=self.responses[mask_or_index],
            descriptors=self.descriptors[mask_or_index],
        )

    @staticmethod
    def concat(first: Keypoints, second: Keypoints) -> Keypoints:
        """The keypoints of ``first`` followed by those of ``second``."""
        return Keypoints(
            *(np.concatenate([getattr(first, f.name), getattr(second, f.name)])
              for f in dataclasses.fields(Keypoints))
        )  # fmt: skip

    @staticmethod
    def empty() -> Keypoints:
        return Keypoints(
            points_xy=np.zeros((0, 2), np.float32),
            sizes=np.zeros(0, np.float32),
            octaves=np.zeros(0, np.int32),
            angles=np.zeros(0, np.float32),
            responses=np.zeros(0, np.float32),
            descriptors=np.zeros((0, 32), np.uint8),
        )


@dataclass(frozen=True)
class MapPoints:
    """Some points of a map, as the tracker reads them (a copy of the map's rows).

    Attributes:
        ids: (P,) int64 map point ids.
        xyz: (P, 3) float64 world positions.
        descriptors: (P, 32) uint8 ORB descriptors.
    """

    ids: np.ndarray
    xyz: np.ndarray
    descriptors: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.ids)
        if self.xyz.shape != (n, 3) or self.descriptors.shape != (n, 32):
            raise ValueError(
                f"MapPoints of {n} ids has xyz {self.xyz.shape} and descriptors "
                f"{self.descriptors.shape}, expected ({n}, 3) and ({n}, 32)"
            )

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Trajectory:
    """A timed sequence of poses.

    Attributes:
        timestamps: (N,) float64 seconds, non-decreasing.
        T_world_cam: (N, 4, 4) float64 camera-to-world transforms.
    """

    timestamps: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        if self.T_world_cam.shape != (len(self.timestamps), 4, 4):
            raise ValueError(
                f"Trajectory.T_world_cam has shape {self.T_world_cam.shape}, "
                f"expected ({len(self.timestamps)}, 4, 4)"
            )

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in the world frame."""
        return self.T_world_cam[:, :3, 3]

    def subset(self, mask_or_index: np.ndarray) -> Trajectory:
        return Trajectory(self.timestamps[mask_or_index], self.T_world_cam[mask_or_index])

    def path_length(self) -> float:
        """Sum of distances between consecutive camera centres (metres or map units)."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())


@dataclass(frozen=True)
class KeypointDetail:
    """What became of each keypoint of one frame, for the viewer.

    Filled by ``VisualOdometry(record_keypoints=True)`` in ``FrameResult.detail``.

    Attributes:
        points_xy: (N, 2) float32 pixels of the keypoints the filter kept (as detected).
        fate: (N,) uint8 per kept keypoint, one of :data:`FATES` (index = code).
        dropped_xy: (M, 2) float32 pixels of the keypoints the filter dropped.
        dropped_class: (M,) int64 the filter's class of each dropped keypoint (its
            ``classify``), -1 when the filter has none.
    """

    points_xy: np.ndarray
    fate: np.ndarray
    dropped_xy: np.ndarray
    dropped_class: np.ndarray


FATES = ("unmatched", "inlier", "outlier", "new")  # KeypointDetail.fate codes 0..3
