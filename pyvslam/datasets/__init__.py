"""Datasets: open a sequence by name (``TUM/fr1_room``, ``KITTI/07``, ``demo``) or from files.

>>> seq = open_sequence("KITTI/07", data_root="../shared/data")   # doctest: +SKIP
>>> frame = seq.frame(0)          # Frame(index, timestamp, image (H, W) uint8)
>>> seq.camera, seq.ground_truth  # Camera, Trajectory or None

The data root is ``--data-root``, else the ``PYVSLAM_DATA`` environment variable, else ``./data``.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..camera import Camera
from ..errors import ConfigError, DatasetError, not_found
from .base import Sequence
from .camera_file import read_camera_file
from .folder import FolderSequence
from .kitti import KittiSequence
from .registry import (
    DEMO_NAME,
    canonical_name,
    demo_path,
    download_command,
    list_registered,
    sequence_path,
)
from .tum import TumSequence
from .video import VideoSequence

DATA_ENV = "PYVSLAM_DATA"


def resolve_data_root(data_root: str | Path | None) -> Path:
    """``data_root`` if given, else ``$PYVSLAM_DATA``, else ``./data`` (not made absolute)."""
    if data_root is not None and str(data_root) != "":
        return Path(data_root).expanduser()
    env = os.environ.get(DATA_ENV)
    return Path(env).expanduser() if env else Path("data")


def open_sequence(
    name: str | None = None,
    *,
    data_root: str | Path | None = None,
    images: str | Path | None = None,
    video: str | Path | None = None,
    camera: str | Path | Camera | None = None,
    max_time_diff: float = 0.02,
) -> Sequence:
    """Open a sequence by name, or an image folder / video file with a camera file.

    Args:
        name: ``TUM/...``, ``KITTI/NN`` or ``demo``; None (with no images/video) is the demo clip.
            A path on disk works too: a TUM-layout folder (rgb.txt), a clip folder holding
            ``images/``, an image folder, or a video file.
        data_root: where ``TUM/`` and ``KITTI/`` live (see :func:`resolve_data_root`).
        images: a folder of images (a :class:`FolderSequence`).
        video: a video file (a :class:`VideoSequence`).
        camera: an ORB-SLAM3 camera file or a :class:`Camera`; overrides the dataset's own.
        max_time_diff: seconds, for associating TUM-format ground truth to image timestamps.

    Raises:
        ConfigError: more than one of name / images / video.
        DatasetError: the sequence is not there (the message says where it looked and how to
            download it) or one of its files is malformed.
    """
    if isinstance(name, os.PathLike):
        name = os.fspath(name)
        if not Path(name).exists():
            raise DatasetError(not_found(name, "sequence path"))
    for what, value in (("name", name), ("images", images), ("video", video)):
        if value is not None and not isinstance(value, (str, os.PathLike)):
            raise ConfigError(f"{what} must be a str or a path, got {type(value).__name__}")
    if sum(x is not None for x in (name, images, video)) > 1:
        raise ConfigError("give one of a sequence name, images=DIR or video=FILE, not several")
    cam = camera if isinstance(camera, Camera) else None
    cam_file = None if isinstance(camera, Camera) else camera
    if images is not None:
        return FolderSequence(images, camera=cam, camera_file=cam_file, max_time_diff=max_time_diff)
    if video is not None:
        return VideoSequence(video, camera=cam, camera_file=cam_file)
    if name is not None and _is_path(name):
        return _open_path(Path(name), cam, cam_file, max_time_diff)
    if name is not None and _looks_like_path(name):
        raise DatasetError(
            f"{not_found(name, 'sequence path')}; expected an existing folder or video file, "
            "or a sequence name (TUM/fr1_room, KITTI/07, demo)"
        )
    canon = canonical_name(name or DEMO_NAME)
    if canon == DEMO_NAME:
        return FolderSequence(
            demo_path() / "images",
            camera=cam,
            camera_file=cam_file,
            max_time_diff=max_time_diff,
            name="demo/kitti07",
        )
    return _open_named(name or canon, resolve_data_root(data_root), cam, cam_file, max_time_diff)


def _open_named(
    typed: str, root: Path, cam: Camera | None, cam_file: str | Path | None, max_time_diff: float
) -> Sequence:
    """A TUM or KITTI sequence under ``root``, or a one-line error saying how to get it."""
    canon = canonical_name(typed)
    folder = sequence_path(canon, root)
    hint = _download_hint(typed, canon)
    if canon.startswith("TUM/"):
        if not (folder / "rgb.txt").is_file():
            raise DatasetError(f"rgb.txt not found in {folder}; {hint}")
        return TumSequence(
            folder, camera=cam, camera_file=cam_file, max_time_diff=max_time_diff, name=canon
        )
    if not (folder / "image_0").is_dir():
        raise DatasetError(f"image_0 not found in {folder}; {hint}")
    if cam is None and cam_file is not None:
        cam = read_camera_file(cam_file)
    return KittiSequence(root / "KITTI", canon.partition("/")[2], camera=cam)


def _is_path(name: str | Path) -> bool:
    """A name that is not ``TUM/``, ``KITTI/`` or ``demo`` but exists on disk is a path."""
    family = str(name).strip().partition("/")[0].upper()
    return family not in ("TUM", "KITTI", "DEMO") and Path(name).exists()


def _looks_like_path(name: str) -> bool:
    """A name that is no sequence name but is written like a path (``/tmp/x``, ``clip.mp4``)."""
    text = str(name).strip()
    family = text.partition("/")[0].upper()
    if family in ("TUM", "KITTI", "DEMO"):
        return False
    return (
        text.startswith(("/", ".", "~")) or "\\" in text or Path(text).suffix != "" or ("/" in text)
    )


def _open_path(
    path: Path, cam: Camera | None, cam_file: str | Path | None, max_time_diff: float
) -> Sequence:
    """A folder in TUM layout (rgb.txt), a clip folder (images/), an image folder, or a video."""
    if path.is_file():
        return VideoSequence(path, camera=cam, camera_file=cam_file)
    if (path / "rgb.txt").is_file():
        return TumSequence(path, camera=cam, camera_file=cam_file, max_time_diff=max_time_diff)
    if (path / "image_0").is_dir():  # a KITTI sequence folder: <root>/sequences/NN
        if path.parent.name != "sequences":
            raise DatasetError(
                f"{path} looks like a KITTI sequence (image_0/) but is not in a sequences/ "
                "folder; expected <root>/KITTI/sequences/NN (run with --seq KITTI/NN "
                "--data-root <root>), or pass --images with its image_0 folder and --camera"
            )
        if cam is None and cam_file is not None:
            cam = read_camera_file(cam_file)
        return KittiSequence(path.parent.parent, path.name, camera=cam)
    images = path / "images" if (path / "images").is_dir() else path
    return FolderSequence(images, camera=cam, camera_file=cam_file, max_time_diff=max_time_diff)


def _download_hint(typed: str, canon: str) -> str:
    if canon in set(list_registered()):
        return f"run `{download_command(typed)}` or pass --data-root"
    return "pass --data-root (it is not a registered sequence, so it cannot be downloaded)"


__all__ = [
    "FolderSequence",
    "KittiSequence",
    "Sequence",
    "TumSequence",
    "VideoSequence",
    "canonical_name",
    "list_registered",
    "open_sequence",
    "read_camera_file",
    "resolve_data_root",
]
