"""Lens distortion for the synthetic cameras: the OpenCV radial-tangential model, both ways.

The renderer needs the ray of every *distorted* pixel, so it inverts the model
``x_d = distort(x)`` on normalized coordinates (x = X/Z, y = Y/Z) by Newton's method, to far
below a thousandth of a pixel. The forward model is OpenCV's (``cv2.projectPoints``), the one
that :meth:`pyvslam.camera.Camera.undistort_points` inverts.
"""

from __future__ import annotations

import numpy as np

from ...camera import Camera
from ...errors import ConfigError

# TUM freiburg1's RGB camera (640x480), as the TUM RGB-D benchmark publishes it.
FR1_INTRINSICS = (517.306408, 516.469215, 318.643040, 255.313989)  # fx fy cx cy, pixels
FR1_DISTORTION = (0.262383, -0.953104, -0.005358, 0.002628, 1.163314)  # k1 k2 p1 p2 k3


def fr1_camera(width: int = 640, height: int = 480, distortion: float = 1.0) -> Camera:
    """Freiburg1's camera scaled to ``width`` x ``height``; its distortion times ``distortion``."""
    if width < 16 or height < 16:
        raise ConfigError(f"synth image size must be at least 16x16 pixels, got {width}x{height}")
    fx, fy, cx, cy = FR1_INTRINSICS
    sx, sy = width / 640.0, height / 480.0
    dist = tuple(float(distortion) * k for k in FR1_DISTORTION)
    return Camera(
        width, height, fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5, dist
    )


def distort(x: np.ndarray, y: np.ndarray, dist) -> tuple[np.ndarray, np.ndarray]:
    """Ideal normalized coordinates (any shape) -> distorted normalized coordinates."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort(xd: np.ndarray, yd: np.ndarray, dist, iterations: int = 20):
    """Distorted normalized coordinates -> ideal ones, by Newton's method (numeric Jacobian).

    Raises:
        ConfigError: the model does not invert here (the distortion folds the image over).
    """
    xd, yd = np.asarray(xd, np.float64), np.asarray(yd, np.float64)
    x, y = xd.copy(), yd.copy()
    h = 1e-7
    for _ in range(iterations):
        fx, fy = distort(x, y, dist)
        rx, ry = fx - xd, fy - yd
        ax, ay = distort(x + h, y, dist)
        bx, by = distort(x, y + h, dist)
        j11, j21, j12, j22 = (ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        x = x - (j22 * rx - j12 * ry) / det
        y = y - (j11 * ry - j21 * rx) / det
    fx, fy = distort(x, y, dist)
    if not np.all(np.hypot(fx - xd, fy - yd) < 1e-9):
        raise ConfigError(f"lens distortion {tuple(dist)} does not invert over the image")
    return x, y


def pixel_rays(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """(M, 2) distorted pixel coordinates -> (M, 3) float32 camera-frame rays with z = 1."""
    xd = (pixels[:, 0] - camera.cx) / camera.fx
    yd = (pixels[:, 1] - camera.cy) / camera.fy
    x, y = undistort(xd, yd, camera.dist)
    return np.stack([x, y, np.ones_like(x)], axis=1).astype(np.float32)


def interpolate_rays(xs: np.ndarray, ys: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(M, 3) float32 rays at (M, 2) sub-pixel positions, bilinear in the (H, W) ray grids
    (linear extrapolation past the border)."""
    h, w = xs.shape
    col = np.clip(np.floor(pixels[:, 0]).astype(np.int64), 0, w - 2)
    row = np.clip(np.floor(pixels[:, 1]).astype(np.int64), 0, h - 2)
    fu, fv = pixels[:, 0] - col, pixels[:, 1] - row
    out = [np.ones(len(pixels))]
    for grid in (ys, xs):
        top = grid[row, col] * (1 - fu) + grid[row, col + 1] * fu
        bottom = grid[row + 1, col] * (1 - fu) + grid[row + 1, col + 1] * fu
        out.insert(0, top * (1 - fv) + bottom * fv)
    return np.stack(out, axis=1).astype(np.float32)
