"""What a hand-held camera adds to the ideal image: motion blur, a rolling shutter, auto-exposure
gain changes, sensor noise and 8-bit quantization (lens distortion is the camera's, see
:mod:`.lens`). Every effect is deterministic: the same seed gives the same bytes.

Timing convention: a frame's timestamp is the middle of the exposure of the image's *centre
row*. With a rolling shutter of readout time ``readout_s``, row r (of H) is exposed around
``t + (r / (H - 1) - 0.5) * readout_s``: the first row half a readout earlier, the last half a
readout later. The ground truth is the pose at the timestamp, so it is the pose of the centre
row, mid-exposure, with every effect on or off.

Motion blur is a per-pixel approximation of the average of the images over the exposure: each
pixel's scene point (from the rendered depth) is followed from the start to the end of its row's
exposure, and the sharp image is averaged over samples about a pixel apart (bicubic) along that
image motion. For a turning camera it matches the average of 41 sub-renders to a median 0.1
grey level (tests/test_synth_handheld.py); at depth edges, where neighbours move differently,
it is approximate. Averaging full sub-renders instead costs one render per sample: on
rotation_handheld 10.5 renders a frame on average, 1.7 s of CPU against about 0.1 s for this
(``python benchmarks/bench_synth.py --effects --subrenders``; benchmarks/RESULTS.md).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, replace

import cv2
import numpy as np

from ...errors import ConfigError
from . import lens
from .render import Renderer, View

EFFECTS = ("blur", "rolling_shutter", "gain", "noise", "distortion")
LEGACY_GAIN = 0.04  # the plain presets' gain wobble: 4 % over 150 frames
MAX_BLUR_SAMPLES = 25


@dataclass(frozen=True)
class Imaging:
    """The sensor's effects and their strengths; a strength of 0 turns an effect off.

    Attributes:
        exposure_s: exposure time of one row, seconds; the camera's motion in it blurs the image.
        readout_s: rolling shutter: seconds from the first row's exposure to the last one's.
        gain_drift: auto-exposure: the largest relative gain change of a smooth curve (periods of
            8 and 3.3 s), e.g. 0.2 = +-20 %; bright pixels clip at 255. At 0 the gain wobbles by
            4 % instead (the plain presets' look).
        read_noise: Gaussian read noise, grey levels (standard deviation).
        shot_noise: signal-dependent noise: variance (grey levels^2) per grey level of signal.
        distortion: scale of freiburg1's lens distortion (1 = fr1's k1 k2 p1 p2 k3; 0 = pinhole).
    """

    exposure_s: float = 0.0
    readout_s: float = 0.0
    gain_drift: float = 0.0
    read_noise: float = 1.5
    shot_noise: float = 0.0
    distortion: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"imaging {f.name} must be a finite number >= 0, got {value}")
        if self.gain_drift >= 1.0:
            raise ConfigError(f"imaging gain_drift must be below 1, got {self.gain_drift}")


PLAIN = Imaging()
HANDHELD = Imaging(
    exposure_s=0.015,
    readout_s=0.030,
    gain_drift=0.2,
    read_noise=2.0,
    shot_noise=0.1,
    distortion=1.0,
)


def with_effects(names: Iterable[str], strength: Imaging = HANDHELD) -> Imaging:
    """:data:`PLAIN` with only the named effects (of :data:`EFFECTS`) at ``strength``'s values."""
    names = list(names)
    unknown = [n for n in names if n not in EFFECTS]
    if unknown:
        raise ConfigError(f"unknown imaging effect {unknown[0]!r}; allowed: {', '.join(EFFECTS)}")
    chosen = {
        "blur": ("exposure_s",),
        "rolling_shutter": ("readout_s",),
        "gain": ("gain_drift",),
        "noise": ("read_noise", "shot_noise"),
        "distortion": ("distortion",),
    }
    keys = [k for n in names for k in chosen[n]]
    return replace(PLAIN, **{k: getattr(strength, k) for k in keys})


def parse_effects(text: str | None) -> Imaging | None:
    """``"blur,noise"``, ``"none"`` or ``"all"`` -> the imaging; None stays None (the preset's)."""
    if text is None:
        return None
    if text.strip() == "all":
        return HANDHELD
    if text.strip() == "none":
        return PLAIN
    return with_effects(n.strip() for n in text.split(",") if n.strip())


def row_times(t: float, imaging: Imaging, height: int) -> np.ndarray:
    """(H,) mid-exposure time of every row (seconds), or (1,) ``[t]`` for a global shutter."""
    if imaging.readout_s == 0:
        return np.array([t], np.float64)
    return t + (np.arange(height) / (height - 1) - 0.5) * imaging.readout_s


def gain_at(imaging: Imaging, seed: int, t: float, index: int) -> float:
    """The exposure gain of frame ``index`` at ``t`` seconds after the start."""
    phases = np.random.default_rng([seed, 99]).uniform(0, 2 * np.pi, size=3)
    if imaging.gain_drift == 0:
        return 1.0 + LEGACY_GAIN * np.sin(2 * np.pi * index / 150.0 + phases[0])
    curve = 0.6 * np.sin(2 * np.pi * t / 8.0 + phases[1]) + 0.4 * np.sin(
        2 * np.pi * t / 3.3 + phases[2]
    )
    return 1.0 + imaging.gain_drift * float(curve)


def sensor(signal: np.ndarray, imaging: Imaging, rng: np.random.Generator) -> np.ndarray:
    """Add read and shot noise to ``signal`` ((H, W) grey levels) and quantize: (H, W) uint8."""
    if imaging.shot_noise == 0:
        noise = rng.normal(0.0, imaging.read_noise, signal.shape)
    else:
        sigma = np.sqrt(imaging.read_noise**2 + imaging.shot_noise * np.maximum(signal, 0.0))
        noise = rng.standard_normal(signal.shape) * sigma
    return np.clip(np.rint(signal + noise), 0, 255).astype(np.uint8)


def expose(
    renderer: Renderer,
    pose_at: Callable[[np.ndarray], np.ndarray],
    t: float,
    imaging: Imaging,
) -> View:
    """The sharp or motion-blurred view of the frame at ``t`` (seconds after the start).

    Args:
        pose_at: times (N,) in seconds after the start -> T_world_cam (N, 4, 4).
    """
    times = row_times(t, imaging, renderer.camera.height)
    poses = pose_at(times)
    view = renderer.render(poses if len(poses) > 1 else poses[0])
    if imaging.exposure_s == 0:
        return view
    half = imaging.exposure_s / 2
    image = motion_blur(view, renderer, poses, pose_at(times - half), pose_at(times + half))
    return View(image, view.plane, view.depth)


def motion_blur(
    view: View, renderer: Renderer, centre: np.ndarray, start: np.ndarray, end: np.ndarray
) -> np.ndarray:
    """Average ``view.image`` along each pixel's image motion over the exposure.

    Args:
        centre, start, end: (L, 4, 4) T_world_cam of each row (L = H) or of the frame (L = 1)
            at the middle, start and end of the exposure.

    Returns:
        (H, W) float32 grey levels.
    """
    cam = renderer.camera
    h, w = cam.height, cam.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    first, last = (image_motion(view, renderer, centre, other) for other in (start, end))
    step = last - first
    # samples about a pixel apart along the longest blurs but the fastest 1 % of pixels
    length = float(np.percentile(np.hypot(step[0], step[1]), 99))
    samples = int(np.clip(np.ceil(length) + 1, 2, MAX_BLUR_SAMPLES))
    total = np.zeros((h, w), np.float32)
    for k in range(samples):
        frac = (k + 0.5) / samples  # the middles of equal parts of the exposure
        # the point that sits at (u, v) at this instant was at (u, v) - shift mid-exposure;
        # bicubic reads, as bilinear ones add their own blur (a 2 px smear came out with 11 %
        # less gradient energy than the average of 41 sub-renders; bicubic: 3-4 % more)
        map_x = u - (first[0] + step[0] * frac)
        map_y = v - (first[1] + step[1] * frac)
        total += cv2.remap(view.image, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return total / samples


def image_motion(view: View, renderer: Renderer, centre, other) -> np.ndarray:
    """(2, H, W) float32 pixel displacement of each pixel's scene point from ``centre`` to
    ``other`` poses; the sky moves as a point at infinity."""
    cam = renderer.camera
    h, w = cam.height, cam.width
    rays = renderer.rays.reshape(h, w, 3)
    inverse_depth = np.where(np.isfinite(view.depth), 1.0 / view.depth, 0.0).astype(np.float32)
    R_c, C_c = centre[:, :3, :3], centre[:, :3, 3]
    R_o, C_o = other[:, :3, :3], other[:, :3, 3]
    R_rel = np.einsum("lji,ljk->lik", R_o, R_c).astype(np.float32)  # R_o^T R_c, per row
    t_rel = np.einsum("lji,lj->li", R_o, C_c - C_o).astype(np.float32)  # R_o^T (C_c - C_o)
    # X_other / depth = R_rel d + t_rel / depth: projective, so it also holds for the sky
    moved = [
        rays[..., 0] * R_rel[:, i, 0, None]
        + rays[..., 1] * R_rel[:, i, 1, None]
        + R_rel[:, i, 2, None]
        + t_rel[:, i, None] * inverse_depth
        for i in range(3)
    ]
    ahead = moved[2] > 1e-6  # a point that would pass behind the camera: no blur there
    z = np.where(ahead, moved[2], 1.0)
    xd, yd = lens.distort(moved[0] / z, moved[1] / z, cam.dist)
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    motion = np.stack([cam.fx * xd + cam.cx - u, cam.fy * yd + cam.cy - v])
    return np.where(ahead, motion, 0.0).astype(np.float32)
