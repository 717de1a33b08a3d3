"""TUM RGB-D sequences (Sturm et al., IROS 2012): ``rgb.txt``, ``groundtruth.txt``, the camera.

Only the colour images are used (as gray); depth is ignored. The intrinsics are the ones TUM
publishes for freiburg1/2/3, picked from the folder name; a camera file (``camera.yaml`` in the
folder, or one passed in) always overrides them.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import CameraError, DatasetError
from ..io import poses_from_tq
from ..types import Trajectory
from .base import Sequence, check_timestamps, parse_floats, read_image_file, read_number_rows
from .camera_file import read_camera_file

log = logging.getLogger(__name__)

# Published by TUM for the 640x480 colour camera of each recording setup; fr3 is undistorted.
TUM_CAMERAS: dict[int, Camera] = {
    1: Camera(640, 480, 517.306408, 516.469215, 318.643040, 255.313989,
              (0.262383, -0.953104, -0.005358, 0.002628, 1.163314)),
    2: Camera(640, 480, 520.908620, 521.007327, 325.141442, 249.701764,
              (0.231222, -0.784899, -0.003257, -0.000105, 0.917205)),
    3: Camera(640, 480, 535.4, 539.2, 320.1, 247.6),
}  # fmt: skip

_FREIBURG = re.compile(r"freiburg([123])")


class TumSequence(Sequence):
    """A TUM RGB-D folder: ``rgb.txt`` + ``rgb/*.png`` (+ ``groundtruth.txt``).

    Args:
        folder: the sequence folder, e.g. ``data/TUM/rgbd_dataset_freiburg1_room``.
        camera: intrinsics to use instead of any file or published values.
        camera_file: an ORB-SLAM3 settings file; else ``folder/camera.yaml`` if present, else
            the published freiburg1/2/3 camera named by the folder.
        max_time_diff: seconds; an image gets the ground-truth pose nearest in time if it is
            at most this far away.
        name: display name (default: the folder name).

    Attributes:
        image_paths: (N,) paths of the colour images, in rgb.txt order.
        ground_truth: gt poses at the image timestamps (images without a gt pose within
            ``max_time_diff`` are left out), or None when there is no groundtruth.txt.
    """

    family = "TUM"

    def __init__(
        self,
        folder: str | Path,
        camera: Camera | None = None,
        camera_file: str | Path | None = None,
        max_time_diff: float = 0.02,
        name: str | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.name = name or self.folder.name
        self.timestamps, self.image_paths = read_rgb_list(self.folder / "rgb.txt")
        self.camera = camera or _choose_camera(self.folder, camera_file)
        gt_path = self.folder / "groundtruth.txt"
        self.ground_truth = None
        if gt_path.is_file():
            self.ground_truth = associate(
                read_tum_trajectory(gt_path), self.timestamps, max_time_diff, gt_path
            )
            log.debug(
                "%s: %d of %d images have a gt pose", self.name, len(self.ground_truth), len(self)
            )

    def _read_image(self, index: int) -> np.ndarray:
        return read_image_file(self.image_paths[index])


def _choose_camera(folder: Path, camera_file: str | Path | None) -> Camera:
    """A given camera file, else ``folder/camera.yaml``, else the freiburg camera of the name."""
    if camera_file is not None:
        return read_camera_file(camera_file)
    if (folder / "camera.yaml").is_file():
        return read_camera_file(folder / "camera.yaml")
    match = _FREIBURG.search(folder.name)
    if match:
        return TUM_CAMERAS[int(match.group(1))]
    raise CameraError(
        f"no camera for {folder}: its name does not say freiburg1/2/3 and it holds no camera.yaml; "
        "pass a camera file (ORB-SLAM3 format) with --camera"
    )


def read_rgb_list(path: Path) -> tuple[np.ndarray, list[Path]]:
    """``rgb.txt`` rows ``timestamp filename`` -> ((N,) float64 seconds, N image paths).

    Raises:
        DatasetError: the file is missing or empty, a row is malformed, or timestamps go back.
    """
    if not path.is_file():
        raise DatasetError(f"rgb.txt not found in {path.parent}")
    rows = read_number_rows(path, 2, "timestamp filename rows")
    stamps = np.array([parse_floats(path, line, f[:1])[0] for line, f in rows])
    check_timestamps(path, [line for line, _ in rows], stamps)
    return stamps, [path.parent / f[1] for _, f in rows]


def read_tum_trajectory(path: str | Path) -> Trajectory:
    """A TUM-format trajectory file (``t tx ty tz qx qy qz qw`` per row; '#' comments).

    Returns:
        Trajectory with (N,) timestamps in seconds and (N, 4, 4) T_world_cam.

    Raises:
        DatasetError: missing/empty file, a row without 8 numbers, NaN/inf, a zero quaternion,
            or timestamps that go backwards (each naming file:line).
    """
    path = Path(path)
    rows = read_number_rows(path, 8, "t tx ty tz qx qy qz qw rows")
    data = np.empty((len(rows), 8))
    for i, (line, fields) in enumerate(rows):
        if len(fields) != 8:
            raise DatasetError(
                f"{path}:{line}: expected 8 numbers (t tx ty tz qx qy qz qw), got {len(fields)}"
            )
        data[i] = parse_floats(path, line, fields)
        if np.linalg.norm(data[i, 4:]) < 1e-9:
            raise DatasetError(f"{path}:{line}: quaternion qx qy qz qw is zero")
    check_timestamps(path, [line for line, _ in rows], data[:, 0])
    poses = poses_from_tq(data[:, 1:4], data[:, 4:8])  # pose conversions live in pyvslam.io
    return Trajectory(timestamps=data[:, 0].copy(), T_world_cam=poses)


def associate(
    ground_truth: Trajectory, timestamps: np.ndarray, max_time_diff: float, source: object = None
) -> Trajectory:
    """The gt pose nearest in time to each image timestamp, where one lies within the bound.

    Args:
        ground_truth: gt trajectory, timestamps non-decreasing.
        timestamps: (N,) image timestamps, seconds.
        max_time_diff: seconds; images further than this from every gt pose are left out.
        source: the ground-truth file, for the message when none of its poses fits an image.

    Returns:
        Trajectory of M <= N poses carrying the *image* timestamps, so evaluation matches by time.

    Raises:
        DatasetError: the ground truth has poses but none within ``max_time_diff`` of an image
            (another recording, or another clock).
    """
    gt_t = ground_truth.timestamps
    stamps = np.asarray(timestamps, dtype=np.float64)
    right = np.clip(np.searchsorted(gt_t, stamps), 0, len(gt_t) - 1)
    left = np.clip(right - 1, 0, len(gt_t) - 1)
    nearest = np.where(np.abs(gt_t[left] - stamps) <= np.abs(gt_t[right] - stamps), left, right)
    ok = np.abs(gt_t[nearest] - stamps) <= max_time_diff
    if len(gt_t) and len(stamps) and not ok.any():
        raise DatasetError(
            f"{source or 'ground truth'}: no pose lies within {max_time_diff} s of an image; "
            f"its poses span {gt_t[0]:.3f}..{gt_t[-1]:.3f} s, the images {stamps.min():.3f}.."
            f"{stamps.max():.3f} s (expected ground truth of the same recording, same clock)"
        )
    return Trajectory(
        timestamps=stamps[ok].copy(), T_world_cam=ground_truth.T_world_cam[nearest[ok]]
    )
