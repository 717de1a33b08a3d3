"""Writing a synthetic sequence: frames, masks, ground truth and camera, atomically.

The sequence is rendered into a hidden temporary folder beside the destination and renamed into
place only when every file is written, so a half-done render never looks complete.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ...camera import Camera
from ...config import check_seed
from ...errors import ConfigError, OutputError
from ...io import make_temp_dir, write_tum
from ...types import Trajectory
from . import textures
from .presets import DEFAULT_FRAMES, get_preset
from .render import Renderer
from .scene import Scene

log = logging.getLogger(__name__)

MARKER = "synth.json"  # a folder holding this file is a synth output and may be replaced
NOISE_SIGMA = 1.5  # grey levels of Gaussian sensor noise
FORMAT_VERSION = 1


def camera_for(width: int = 640, height: int = 480) -> Camera:
    """The synthetic pinhole camera: 525 px focal length at 640 px width (about 63 deg wide)."""
    if width < 16 or height < 16:
        raise ConfigError(f"synth image size must be at least 16x16 pixels, got {width}x{height}")
    focal = 525.0 * width / 640.0
    return Camera(width, height, focal, focal, (width - 1) / 2.0, (height - 1) / 2.0)


# Peak memory of a render, measured with ru_maxrss on 2-frame renders (640x480: 237 MB,
# 1280x960: 364 MB, 2560x1920: 854 MB): about 200 MB plus 140 bytes per pixel, rounded up.
RENDER_BASE_BYTES = 200 * 2**20
RENDER_BYTES_PER_PIXEL = 140


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), or None unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def check_memory(width: int, height: int) -> None:
    """Refuse an image size whose render would not fit in the memory available."""
    need = RENDER_BASE_BYTES + RENDER_BYTES_PER_PIXEL * width * height
    have = available_memory()
    if have is not None and need > have:
        raise ConfigError(
            f"synth {width}x{height}: rendering needs about {need / 2**30:.1f} GiB of memory, "
            f"{have / 2**30:.1f} GiB is available; choose a smaller --width/--height"
        )


def trajectory_for(preset: str, frames: int | None = None) -> Trajectory:
    """The exact ground-truth path of ``preset``: (frames,) timestamps and T_world_cam."""
    frames = DEFAULT_FRAMES if frames is None else frames
    if int(frames) != frames or frames < 2:
        raise ConfigError(f"synth needs at least 2 frames (a whole number), got {frames}")
    return get_preset(preset).path(int(frames))


def scene_for(preset: str, seed: int = 0, frames: int | None = None, width: int = 640) -> Scene:
    """The scene of ``preset`` built from ``seed``, big enough for the path of ``frames``.

    Texture resolution follows the image ``width`` (full detail from 640 pixels up), so small
    test renders build fast; the geometry does not depend on it.
    """
    detail = min(1.0, width / 640.0)
    return get_preset(preset).scene(
        seed, trajectory_for(preset, frames), textures.load_photos(), detail
    )


def render(
    out: str | Path,
    preset: str = "drive",
    frames: int | None = None,
    seed: int = 0,
    width: int = 640,
    height: int = 480,
    progress: bool = False,
) -> Path:
    """Render ``preset`` into the folder ``out`` in the TUM layout; returns the folder.

    Args:
        out: destination folder; it must be missing, empty, or an earlier synth output
            (which is replaced).
        preset: one of :data:`PRESETS`.
        frames: number of frames (default 300).
        seed: picks the textures, the noise and the lighting; the path is the preset's own.
        width, height: image size in pixels.
        progress: show a progress bar on stderr.

    Raises:
        ConfigError: unknown preset or impossible size/frame count.
        OutputError: ``out`` is a file or a non-empty folder that is not a synth output.
    """
    out = Path(out)
    seed = check_seed(seed)
    spec = get_preset(preset)
    camera = camera_for(width, height)
    check_memory(width, height)
    path = trajectory_for(preset, frames)
    _check_destination(out)
    started = time.perf_counter()
    photos = textures.load_photos()
    scene = spec.scene(seed, path, photos, min(1.0, width / 640.0))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = make_temp_dir(out.parent, prefix=f".{out.name}.tmp-")
    except OSError as exc:
        raise OutputError(f"cannot write synth output {out}: {exc.strerror or exc}") from None
    try:
        _write_frames(tmp, Renderer(scene, camera), path, seed, progress, preset)
        _write_metadata(tmp, camera, path, spec.fps, preset, seed, bool(photos))
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    seconds = time.perf_counter() - started
    log.info(
        "synth %s: %d frames %dx%d in %.1f s -> %s", preset, len(path), width, height, seconds, out
    )
    return out


def _check_destination(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"synth output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise OutputError(
            f"refusing to write into {out}: the folder is not empty and holds no {MARKER} "
            "(it is not an earlier synth output); pass a new or empty folder"
        )


def _write_frames(
    folder: Path, renderer: Renderer, path: Trajectory, seed: int, progress: bool, name: str
) -> None:
    (folder / "rgb").mkdir()
    (folder / "mask").mkdir()
    dense = np.array([p.dense for p in renderer.scene.planes] + [False])  # index -1: sky
    shading = _vignette(renderer.camera)
    phase = float(np.random.default_rng([seed, 99]).uniform(0, 2 * np.pi))
    for i in tqdm(range(len(path)), desc=f"synth {name}", disable=not progress, unit="frame"):
        view = renderer.render(path.T_world_cam[i])
        gain = 1.0 + 0.04 * np.sin(2 * np.pi * i / 150.0 + phase)  # slow exposure drift
        noise = np.random.default_rng([seed, 100, i]).normal(0.0, NOISE_SIGMA, view.image.shape)
        image = np.clip(np.rint(view.image * shading * gain + noise), 0, 255).astype(np.uint8)
        stamp = f"{path.timestamps[i]:.6f}"
        _write_png(folder / "rgb" / f"{stamp}.png", image)
        _write_png(
            folder / "mask" / f"{stamp}.png", np.where(dense[view.plane], 255, 0).astype(np.uint8)
        )


def _vignette(camera: Camera) -> np.ndarray:
    """(H, W) float32 gain: 1 at the centre, 0.9 in the corners (a real lens darkens them)."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    r2 = ((u - camera.cx) / camera.width) ** 2 + ((v - camera.cy) / camera.height) ** 2
    return (1.0 - 0.2 * r2).astype(np.float32)


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OutputError(f"could not encode {path} as PNG")
    path.write_bytes(data.tobytes())


def _write_metadata(
    folder: Path, camera: Camera, path: Trajectory, fps: float, preset: str, seed: int, photos: bool
) -> None:
    stamps = [f"{t:.6f}" for t in path.timestamps]
    rows = "".join(f"{s} rgb/{s}.png\n" for s in stamps)
    (folder / "rgb.txt").write_text(
        f"# synthetic grey images ({preset}, seed {seed})\n# timestamp filename\n{rows}"
    )
    write_tum(folder / "groundtruth.txt", path)
    (folder / "camera.yaml").write_text(
        "%YAML:1.0\n"
        f"# ORB-SLAM3 settings format. pyvslam synthetic camera ({preset}), undistorted pinhole.\n"
        'File.version: "1.0"\nCamera.type: "PinHole"\n'
        f"Camera.fx: {camera.fx:.6f}\nCamera.fy: {camera.fy:.6f}\n"
        f"Camera.cx: {camera.cx:.6f}\nCamera.cy: {camera.cy:.6f}\n"
        "Camera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\n"
        f"Camera.width: {camera.width}\nCamera.height: {camera.height}\nCamera.fps: {fps:g}\n"
    )
    info = {
        "generator": "pyvslam.datasets.synth",
        "format_version": FORMAT_VERSION,
        "preset": preset,
        "seed": seed,
        "frames": len(path),
        "width": camera.width,
        "height": camera.height,
        "fps": fps,
        "photo_textures": photos,
        "path_length_m": path.path_length(),
        "mask": "mask/<timestamp>.png is 255 where the pixel centre sees dense/repetitive texture",
    }
    (folder / MARKER).write_text(json.dumps(info, indent=2) + "\n")


def _move_into_place(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` onto ``out``; an earlier output there is moved aside, then deleted."""
    old = None
    if out.exists():
        if not any(out.iterdir()):
            out.rmdir()
        else:
            old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
            os.replace(out, old / out.name)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
