"""A video file plus a camera file, decoded lazily with ``cv2.VideoCapture``.

Frames are read in order from one open capture; asking for any other frame seeks
(``CAP_PROP_POS_FRAMES``), which is exact for intra-coded formats and close for the others.
Timestamps are ``index / fps`` with fps from the argument, else the camera file's
``Camera.fps``, else the container's, else 30.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np

from ..camera import Camera
from ..errors import CameraError, DatasetError, not_found
from .base import Sequence
from .camera_file import read_camera_settings

log = logging.getLogger(__name__)

# FFmpeg prints its own complaint about a file it cannot read to the terminal; the DatasetError
# raised for it says the same in one line. A user who wants FFmpeg's words can set this.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

DEFAULT_FPS = 30.0


class VideoSequence(Sequence):
    """The frames of one video file.

    Args:
        path: the video file (any format the bundled FFmpeg reads: mp4, avi, mkv, ...).
        camera: intrinsics to use instead of a camera file.
        camera_file: ORB-SLAM3 settings file; else ``camera.yaml`` beside the video.
        fps: frames/s for the timestamps (see module doc for the fallbacks).
        name: display name (default: the file name).
    """

    family = "video"

    def __init__(
        self,
        path: str | Path,
        camera: Camera | None = None,
        camera_file: str | Path | None = None,
        fps: float | None = None,
        name: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.name = name or self.path.name
        if not self.path.is_file():
            raise DatasetError(not_found(self.path, "video file"))
        self.camera, file_fps = _camera_and_fps(self.path, camera, camera_file)
        capture = self._open()
        try:
            n_frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            container_fps = float(capture.get(cv2.CAP_PROP_FPS))
            if n_frames <= 0:  # some containers do not say; count without decoding to images
                n_frames = 0
                while capture.grab():
                    n_frames += 1
        finally:
            capture.release()
        if n_frames <= 0:
            raise DatasetError(f"video file {self.path}: no frames could be read")
        container_fps = container_fps if np.isfinite(container_fps) and container_fps > 0 else None
        self.fps = fps or file_fps or container_fps or DEFAULT_FPS
        self.timestamps = np.arange(n_frames, dtype=np.float64) / self.fps
        self.ground_truth = None
        self._capture: cv2.VideoCapture | None = None
        self._next_index = 0

    def _open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise DatasetError(
                f"video file {self.path} cannot be opened (not a video, or a codec "
                "the bundled FFmpeg lacks)"
            )
        return capture

    def _read_image(self, index: int) -> np.ndarray:
        if self._capture is None:
            self._capture, self._next_index = self._open(), 0
        if index != self._next_index:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = self._capture.read()
        if not ok or image is None:
            self._next_index = -1  # position unknown: seek next time
            raise DatasetError(f"video file {self.path}: frame {index} could not be decoded")
        self._next_index = index + 1
        return image

    def check_setup(self, tries: int = 10) -> None:
        """As :meth:`Sequence.check_setup`, then the capture is closed so that the run decodes
        from the start of the file rather than seeking back (exact only for intra-coded video)."""
        try:
            super().check_setup(tries)
        finally:
            self.close()

    def close(self) -> None:
        """Release the open capture (it is reopened if another frame is asked for)."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None


def _camera_and_fps(
    video: Path, camera: Camera | None, camera_file: str | Path | None
) -> tuple[Camera, float | None]:
    beside = video.parent / "camera.yaml"
    path = Path(camera_file) if camera_file is not None else (beside if beside.is_file() else None)
    if path is None:
        if camera is not None:
            return camera, None
        raise CameraError(
            f"no camera for video {video}: pass --camera FILE (ORB-SLAM3 settings "
            "format) or put a camera.yaml beside the video"
        )
    settings = read_camera_settings(path)
    return camera or settings.camera, settings.fps
