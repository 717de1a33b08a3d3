"""Writing a synthetic sequence: frames, masks, ground truth and camera, atomically.

The sequence is rendered into a hidden temporary folder beside the destination and renamed into
place only when every file is written, so a half-done render never looks complete.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import sys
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
from .imaging import Imaging, expose, gain_at, sensor
from .presets import PRESETS, Preset, get_preset, pinhole_camera
from .render import Renderer
from .scene import Scene

log = logging.getLogger(__name__)

MARKER = "synth.json"  # a folder holding this file is a synth output and may be replaced
FORMAT_VERSION = 1


def camera_for(
    width: int | None = None,
    height: int | None = None,
    preset: str = "drive",
    imaging: Imaging | None = None,
) -> Camera:
    """The camera of ``preset`` at ``width`` x ``height`` (default: the preset's size).

    The plain presets use a pinhole of 525 px focal length at 640 px width (about 63 deg wide);
    the hand-held ones freiburg1's camera, distorted unless ``imaging`` turns distortion off,
    with the rolling shutter's readout time of ``imaging`` (``Camera.readout_s``).
    """
    spec = get_preset(preset)
    width = spec.size[0] if width is None else width
    height = spec.size[1] if height is None else height
    if spec.camera is None:
        return pinhole_camera(width, height)
    imaging = spec.imaging if imaging is None else imaging
    camera = spec.camera(width, height, imaging.distortion)
    return dataclasses.replace(camera, readout_s=imaging.readout_s)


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
    spec = get_preset(preset)
    frames = spec.frames if frames is None else frames
    if int(frames) != frames or frames < 2:
        raise ConfigError(f"synth needs at least 2 frames (a whole number), got {frames}")
    return spec.path(int(frames))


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
    width: int | None = None,
    height: int | None = None,
    progress: bool = False,
    imaging: Imaging | None = None,
) -> Path:
    """Render ``preset`` into the folder ``out`` in the TUM layout; returns the folder.

    Args:
        out: destination folder; it must be missing, empty, or an earlier synth output
            (which is replaced).
        preset: one of :data:`PRESETS`.
        frames: number of frames (default: the preset's, 300 for the plain presets).
        seed: picks the textures, the noise and the lighting; the path is the preset's own.
        width, height: image size in pixels (default: the preset's, mostly 640x480).
        progress: show a progress bar on stderr.
        imaging: blur, rolling shutter, gain, noise and distortion (default: the preset's);
            only the presets with a continuous path (:attr:`Preset.motion`) take blur or a
            rolling shutter.

    Raises:
        ConfigError: unknown preset, impossible size/frame count, or effects the preset
            cannot render.
        OutputError: ``out`` is a file or a non-empty folder that is not a synth output.
    """
    out = Path(out)
    seed = check_seed(seed)
    spec = get_preset(preset)
    imaging = spec.imaging if imaging is None else imaging
    _check_imaging(spec, imaging)
    camera = camera_for(width, height, preset, imaging)
    check_memory(camera.width, camera.height)
    path = trajectory_for(preset, frames)
    _check_destination(out)
    started = time.perf_counter()
    photos = textures.load_photos()
    scene = spec.scene(seed, path, photos, min(1.0, camera.width / 640.0))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = make_temp_dir(out.parent, prefix=f".{out.name}.tmp-")
    except OSError as exc:
        raise OutputError(f"cannot write synth output {out}: {exc.strerror or exc}") from None
    try:
        _write_frames(tmp, Renderer(scene, camera), path, seed, progress, spec, imaging)
        _write_metadata(tmp, camera, path, spec, seed, bool(photos), imaging)
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    seconds = time.perf_counter() - started
    log.info(
        "synth %s: %d frames %dx%d in %.1f s -> %s",
        preset,
        len(path),
        camera.width,
        camera.height,
        seconds,
        out,
    )
    return out


def _check_imaging(spec: Preset, imaging: Imaging) -> None:
    if spec.motion is None and (imaging.exposure_s > 0 or imaging.readout_s > 0):
        movers = [n for n in PRESETS if get_preset(n).motion is not None]
        raise ConfigError(
            f"synth preset {spec.name!r} has no continuous path for motion blur or a rolling "
            f"shutter; use one of {', '.join(movers)}"
        )
    if spec.camera is None and imaging.distortion > 0:
        raise ConfigError(f"synth preset {spec.name!r} has a pinhole camera: no lens distortion")


def _check_destination(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"synth output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise OutputError(
            f"refusing to write into {out}: the folder is not empty and holds no {MARKER} "
            "(it is not an earlier synth output); pass a new or empty folder"
        )


def _write_frames(
    folder: Path,
    renderer: Renderer,
    path: Trajectory,
    seed: int,
    progress: bool,
    spec: Preset,
    imaging: Imaging,
) -> None:
    (folder / "rgb").mkdir()
    (folder / "mask").mkdir()
    dense = np.array([p.dense for p in renderer.scene.planes] + [False])  # index -1: sky
    shading = _vignette(renderer.camera)
    redraw_s = 0.1 if sys.stderr.isatty() else 1.0  # a log file: one redraw a second
    bar = tqdm(
        range(len(path)),
        desc=f"synth {spec.name}",
        disable=not progress,
        unit="frame",
        mininterval=redraw_s,
    )
    for i in bar:
        t = i / spec.fps
        if spec.motion is None:
            view = renderer.render(path.T_world_cam[i])
        else:
            view = expose(renderer, spec.motion, t, imaging)
        signal = view.image * shading * gain_at(imaging, seed, t, i)
        image = sensor(signal, imaging, np.random.default_rng([seed, 100, i]))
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
    folder: Path,
    camera: Camera,
    path: Trajectory,
    spec: Preset,
    seed: int,
    photos: bool,
    imaging: Imaging,
) -> None:
    stamps = [f"{t:.6f}" for t in path.timestamps]
    rows = "".join(f"{s} rgb/{s}.png\n" for s in stamps)
    (folder / "rgb.txt").write_text(
        f"# synthetic grey images ({spec.name}, seed {seed})\n# timestamp filename\n{rows}"
    )
    write_tum(folder / "groundtruth.txt", path)
    (folder / "camera.yaml").write_text(_camera_yaml(camera, spec))
    info = {
        "generator": "pyvslam.datasets.synth",
        "format_version": FORMAT_VERSION,
        "preset": spec.name,
        "seed": seed,
        "frames": len(path),
        "width": camera.width,
        "height": camera.height,
        "fps": spec.fps,
        "photo_textures": photos,
        "path_length_m": path.path_length(),
        "mask": "mask/<timestamp>.png is 255 where the pixel centre sees dense/repetitive texture",
    }
    if spec.motion is not None:
        info["imaging"] = dataclasses.asdict(imaging)
        info["timestamp"] = "middle of the exposure of the centre row (rolling shutter)"
    (folder / MARKER).write_text(json.dumps(info, indent=2) + "\n")


def _camera_yaml(camera: Camera, spec: Preset) -> str:
    """The camera in the ORB-SLAM3 settings format (what the TUM loader reads)."""
    k1, k2, p1, p2, k3 = camera.dist
    kind = "radial-tangential distortion" if camera.is_distorted else "undistorted pinhole"
    text = (
        "%YAML:1.0\n"
        f"# ORB-SLAM3 settings format. pyvslam synthetic camera ({spec.name}), {kind}.\n"
        'File.version: "1.0"\nCamera.type: "PinHole"\n'
        f"Camera.fx: {camera.fx:.6f}\nCamera.fy: {camera.fy:.6f}\n"
        f"Camera.cx: {camera.cx:.6f}\nCamera.cy: {camera.cy:.6f}\n"
        f"Camera.k1: {k1!r}\nCamera.k2: {k2!r}\nCamera.p1: {p1!r}\nCamera.p2: {p2!r}\n"
    )
    if camera.is_distorted:
        text += f"Camera.k3: {k3!r}\n"
    text += (
        f"Camera.width: {camera.width}\nCamera.height: {camera.height}\nCamera.fps: {spec.fps:g}\n"
    )
    if camera.readout_s > 0:  # pyvslam's own key: a rolling shutter's readout time
        text += f"Camera.readout_s: {camera.readout_s!r}\n"
    return text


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
