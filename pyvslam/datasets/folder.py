"""A folder of images plus a camera file: the way to run on your own recordings.

Layout (everything but the images is optional)::

    clip/images/000000.jpg ...   in the order of the numbers in the names (png, jpg, bmp, tif)
    clip/times.txt               one timestamp (s) per image; may also sit inside images/
    clip/camera.yaml             ORB-SLAM3 settings format; may also sit inside images/
    clip/groundtruth.txt         TUM format, associated to the image timestamps

Without ``times.txt`` the timestamps are ``index / fps`` (fps from the camera file, else 30).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import CameraError, DatasetError
from .base import Sequence, read_image_file
from .camera_file import read_camera_settings
from .kitti import list_images, read_times
from .tum import associate, read_tum_trajectory

log = logging.getLogger(__name__)

DEFAULT_FPS = 30.0


class FolderSequence(Sequence):
    """Images of one folder, in the order of the numbers in their names, with a camera file.

    Args:
        images: the image folder.
        camera: intrinsics to use instead of a camera file.
        camera_file: ORB-SLAM3 settings file; else ``camera.yaml`` beside or inside ``images``.
        fps: frames/s for timestamps when there is no times.txt (default: the camera file's
            ``Camera.fps``, else 30).
        max_time_diff: seconds, for associating ``groundtruth.txt`` to the images.
        name: display name (default: the folder name).
    """

    family = "folder"

    def __init__(
        self,
        images: str | Path,
        camera: Camera | None = None,
        camera_file: str | Path | None = None,
        fps: float | None = None,
        max_time_diff: float = 0.02,
        name: str | None = None,
    ) -> None:
        self.image_dir = Path(images)
        self.name = name or self.image_dir.name
        self.image_paths = list_images(self.image_dir)
        self.camera, file_fps = _camera_and_fps(self.image_dir, camera, camera_file)
        self.fps = fps or file_fps or DEFAULT_FPS
        self.timestamps = self._timestamps()
        gt_path = _beside_or_inside(self.image_dir, "groundtruth.txt")
        self.ground_truth = None
        if gt_path is not None:
            self.ground_truth = associate(
                read_tum_trajectory(gt_path), self.timestamps, max_time_diff, gt_path
            )

    def _timestamps(self) -> np.ndarray:
        times = _beside_or_inside(self.image_dir, "times.txt")
        if times is None:
            log.debug("%s: no times.txt, timestamps are index / %.3g fps", self.name, self.fps)
            return np.arange(len(self.image_paths), dtype=np.float64) / self.fps
        stamps = read_times(times)
        if len(stamps) != len(self.image_paths):
            raise DatasetError(
                f"{times}: {len(stamps)} timestamps for {len(self.image_paths)} "
                f"images in {self.image_dir}; expected one per image"
            )
        return stamps

    def _read_image(self, index: int) -> np.ndarray:
        return read_image_file(self.image_paths[index])


def _beside_or_inside(folder: Path, filename: str) -> Path | None:
    for candidate in (folder.parent / filename, folder / filename):
        if candidate.is_file():
            return candidate
    return None


def _camera_and_fps(
    folder: Path, camera: Camera | None, camera_file: str | Path | None
) -> tuple[Camera, float | None]:
    """The camera (given, or from a camera file) and the file's fps if it has one."""
    path = (
        Path(camera_file) if camera_file is not None else _beside_or_inside(folder, "camera.yaml")
    )
    if path is None:
        if camera is not None:
            return camera, None
        raise CameraError(
            f"no camera for image folder {folder}: pass --camera FILE (ORB-SLAM3 settings format) "
            "or put a camera.yaml beside the folder"
        )
    settings = read_camera_settings(path)
    return camera or settings.camera, settings.fps
