"""KITTI odometry sequences (Geiger et al., CVPR 2012), the official layout::

    <root>/sequences/07/image_0/000000.png ...   left gray camera (the one the VO uses)
    <root>/sequences/07/image_1/                 right gray camera, when present
    <root>/sequences/07/calib.txt                P0: 3x4 projection of camera 0
    <root>/sequences/07/times.txt                one timestamp (s) per frame
    <root>/poses/07.txt                          3x4 camera-0-to-world per frame (00..10 only)

Images are rectified, so the camera has no distortion; its size comes from the first image.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import DatasetError, not_found
from ..types import Trajectory
from .base import Sequence, check_timestamps, parse_floats, read_image_file, read_number_rows

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class KittiSequence(Sequence):
    """One KITTI odometry sequence, read lazily from ``image_0``.

    Args:
        root: the folder holding ``sequences/`` and ``poses/`` (``<data_root>/KITTI``); a data
            root holding ``KITTI/sequences`` is accepted too.
        seq: two-digit sequence number, "00".."21".
        camera: intrinsics to use instead of calib.txt P0.

    Attributes:
        image_paths: N paths of the left images (``image_0``), in frame order.
        right_image_dir: ``image_1`` when present (not used by the monocular VO), else None.
        ground_truth: poses at the times.txt timestamps, or None without ``poses/NN.txt``.
    """

    family = "KITTI"

    def __init__(self, root: str | Path, seq: str, camera: Camera | None = None) -> None:
        root = Path(root)
        if not (root / "sequences").is_dir() and (root / "KITTI" / "sequences").is_dir():
            root = root / "KITTI"
        self.root = root
        self.seq = f"{int(seq):02d}" if str(seq).isdigit() else str(seq)
        self.name = f"KITTI/{self.seq}"
        self.folder = root / "sequences" / self.seq
        self.image_dir = self.folder / "image_0"
        self.image_paths = list_images(self.image_dir)
        self.timestamps = read_times(self.folder / "times.txt")
        if len(self.timestamps) != len(self.image_paths):
            raise DatasetError(
                f"{self.folder / 'times.txt'}: {len(self.timestamps)} timestamps for "
                f"{len(self.image_paths)} images in {self.image_dir}; expected one per image"
            )
        right = self.folder / "image_1"
        self.right_image_dir = right if right.is_dir() else None
        self.camera = camera or self._camera_from_calib()
        poses = root / "poses" / f"{self.seq}.txt"
        self.ground_truth = None
        if poses.is_file():
            self.ground_truth = Trajectory(
                self.timestamps.copy(), read_kitti_poses(poses, len(self))
            )

    def _camera_from_calib(self) -> Camera:
        P0 = read_calib(self.folder / "calib.txt")["P0"]
        h, w = read_image_file(self.image_paths[0]).shape[:2]
        return Camera(
            width=w,
            height=h,
            fx=float(P0[0, 0]),
            fy=float(P0[1, 1]),
            cx=float(P0[0, 2]),
            cy=float(P0[1, 2]),
        )

    def _read_image(self, index: int) -> np.ndarray:
        return read_image_file(self.image_paths[index])


def list_images(folder: Path) -> list[Path]:
    """Image files of a folder in frame order, or DatasetError when there are none.

    The order is the number in the names (:func:`frame_order`), so ``0.png, 1.png, ..., 10.png``
    stay in that order where a text sort would put ``10`` after ``1``.
    """
    if not folder.is_dir():
        raise DatasetError(not_found(folder, "image folder", folder=True))
    paths = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    if not paths:
        raise DatasetError(
            f"{folder}: no images found (expected {', '.join(IMAGE_SUFFIXES)} files)"
        )
    return frame_order(folder, paths)


_NUMBERED = re.compile(r"^(.*?)(\d+)(\D*)$")  # a name's last number, with what is around it


def frame_order(folder: Path, paths: list[Path]) -> list[Path]:
    """``paths`` sorted by the number their names carry.

    Names that are numbers (``000042``, ``0.png``, TUM's ``1305031102.175304``) sort by value;
    names that differ only in one number (``frame_7``, ``frame_12``) sort by that number.

    Raises:
        DatasetError: names that give no order (``left.png``, ``b.png``, a mix of spellings)
            or two files with the same number (``1.png``, ``01.png``).
    """
    stems = [p.stem for p in paths]
    keys: list[tuple] | None = None
    try:
        keys = [(float(stem),) for stem in stems]
    except ValueError:
        parts = [_NUMBERED.match(stem) for stem in stems]
        if all(parts) and len({(m.group(1), m.group(3)) for m in parts}) == 1:
            keys = [(int(m.group(2)),) for m in parts]
    if len(paths) > 1 and keys is None:
        examples = ", ".join(sorted(p.name for p in paths)[:3])
        raise DatasetError(
            f"{folder}: image names give no frame order ({examples}, ...); expected names "
            "that are numbers (000000.png, 000001.png, ...) or differ only in one number"
        )
    keys = keys or [(0,)]
    if len(set(keys)) != len(keys):
        seen: dict[tuple, str] = {}
        for key, path in zip(keys, paths, strict=True):
            if key in seen:
                raise DatasetError(
                    f"{folder}: {seen[key]} and {path.name} carry the same frame number"
                )
            seen[key] = path.name
    return [p for _, p in sorted(zip(keys, paths, strict=True), key=lambda kp: kp[0])]


def read_times(path: Path) -> np.ndarray:
    """A ``times.txt`` (first field of each row, seconds) -> (N,) float64, non-decreasing."""
    rows = read_number_rows(path, 1, "timestamps")
    stamps = np.array([parse_floats(path, line, fields[:1])[0] for line, fields in rows])
    check_timestamps(path, [line for line, _ in rows], stamps)
    return stamps


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """``calib.txt`` rows ``Pk: 12 numbers`` -> {"P0": (3, 4) float64, ...}.

    Raises:
        DatasetError: missing file, no P0, or a row without 12 finite numbers (file:line).
    """
    if not path.is_file():
        raise DatasetError(f"calib.txt not found in {path.parent}")
    out = {}
    for line, fields in read_number_rows(path, 1, "projection matrices"):
        key = fields[0].rstrip(":")
        if len(fields) != 13:
            raise DatasetError(
                f"{path}:{line}: expected '{key}:' and 12 numbers, got {len(fields) - 1} numbers"
            )
        out[key] = parse_floats(path, line, fields[1:]).reshape(3, 4)
    if "P0" not in out:
        raise DatasetError(f"{path}: no P0 row (the left gray camera's projection matrix)")
    if out["P0"][0, 0] <= 0 or out["P0"][1, 1] <= 0:
        raise DatasetError(
            f"{path}: P0 focal length must be positive, got {out['P0'][0, 0]}, {out['P0'][1, 1]}"
        )
    return out


def read_kitti_poses(path: Path, n_frames: int) -> np.ndarray:
    """The first ``n_frames`` rows of a KITTI poses file -> (n_frames, 4, 4) T_world_cam.

    The shared clips hold only the rows of the frames present, so extra rows are ignored, but
    fewer rows than frames is an error.
    """
    rows = read_number_rows(path, 12, "3x4 row-major poses")
    if len(rows) < n_frames:
        raise DatasetError(
            f"{path}: {len(rows)} poses for {n_frames} frames; expected at least one pose per frame"
        )
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    for i, (line, fields) in enumerate(rows[:n_frames]):
        if len(fields) != 12:
            raise DatasetError(f"{path}:{line}: expected 12 numbers (3x4 pose), got {len(fields)}")
        poses[i, :3, :] = parse_floats(path, line, fields).reshape(3, 4)
    return poses
