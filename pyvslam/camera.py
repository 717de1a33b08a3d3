"""Pinhole camera with radial-tangential (OpenCV ``k1 k2 p1 p2 k3``) distortion."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import CameraError
from .geometry import project

# Plausibility limits: values past them are typos (a focal length in mm, a principal point in
# the wrong unit) or lenses this model cannot describe, and would run silently to nothing.
PRINCIPAL_MARGIN_PX = 1.0  # cx, cy within the image, give or take a pixel-centre convention
MAX_FOV_DEG = 170.0  # a pinhole projection of a wider view (fx < ~0.044 width) is useless
# |k1|, |k2|, |p1|, |p2|, |k3|: calibrated non-fisheye lenses stay well inside these
DIST_LIMITS = (10.0, 10.0, 1.0, 1.0, 10.0)
MAX_READOUT_S = 1.0  # a rolling shutter reads a frame out within the frame: well under a second


@dataclass(frozen=True)
class Camera:
    """Intrinsics of a monocular camera.

    Attributes:
        width, height: image size in pixels.
        fx, fy, cx, cy: focal lengths and principal point in pixels.
        dist: (k1, k2, p1, p2, k3) distortion coefficients; all zero for rectified images.
        readout_s: rolling shutter: seconds from the first row's exposure to the last one's;
            0 for a global shutter (:mod:`pyvslam.frontend.shutter`).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    readout_s: float = 0.0

    def __post_init__(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy, *self.dist)
        if not np.all(np.isfinite(values)):
            raise CameraError(f"camera intrinsics must be finite numbers, got {values}")
        if self.fx <= 0 or self.fy <= 0:
            raise CameraError(f"camera focal length must be positive, got fx={self.fx} fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"camera image size must be positive, got {self.width}x{self.height}")
        if len(self.dist) != 5:
            raise CameraError(f"camera distortion needs 5 values (k1 k2 p1 p2 k3), got {self.dist}")
        if not (np.isfinite(self.readout_s) and 0.0 <= self.readout_s < MAX_READOUT_S):
            raise CameraError(
                f"camera readout_s (rolling shutter) must be in [0, {MAX_READOUT_S:g}) seconds, "
                f"got {self.readout_s}"
            )
        self._check_plausible()

    def _check_plausible(self) -> None:
        """Refuse intrinsics no real camera has, which would run to an empty trajectory."""
        for key, c, size in (("cx", self.cx, self.width), ("cy", self.cy, self.height)):
            if not -PRINCIPAL_MARGIN_PX <= c <= size + PRINCIPAL_MARGIN_PX:
                raise CameraError(
                    f"camera principal point {key}={c} lies outside the image (0..{size} px)"
                )
        for key, f, size in (("fx", self.fx, self.width), ("fy", self.fy, self.height)):
            fov = np.degrees(2 * np.arctan(size / (2 * f)))
            if fov > MAX_FOV_DEG:
                raise CameraError(
                    f"camera focal length {key}={f} gives a {fov:.1f} degree field of view over "
                    f"{size} px; a pinhole camera sees less than {MAX_FOV_DEG:g} "
                    f"(is {key} in pixels?)"
                )
        names = ("k1", "k2", "p1", "p2", "k3")
        for name, value, limit in zip(names, self.dist, DIST_LIMITS, strict=True):
            if abs(value) > limit:
                raise CameraError(
                    f"camera distortion {name}={value} is beyond what a lens has (|{name}| <= "
                    f"{limit:g}); a fisheye lens needs a model this pinhole camera does not have"
                )

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """(5,) float64 distortion vector in OpenCV's order."""
        return np.asarray(self.dist, dtype=np.float64)

    @property
    def is_distorted(self) -> bool:
        return bool(np.any(self.distortion != 0.0))

    def undistort_points(self, points_xy: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) -> ideal pinhole pixels (N, 2) float64, same K."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        if not self.is_distorted or len(pts) == 0:
            return pts.copy()
        out = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.K, self.distortion, P=self.K)
        return out.reshape(-1, 2)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) -> ideal (undistorted) pixels (N, 2) float64."""
        return project(self.K, np.asarray(points_cam, dtype=np.float64).reshape(-1, 3))[0]

    def scaled(self, factor: float) -> Camera:
        """The same camera for images resized by ``factor``."""
        return Camera(
            width=round(self.width * factor),
            height=round(self.height * factor),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            dist=self.dist,
            readout_s=self.readout_s,
        )
