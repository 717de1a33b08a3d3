"""What every dataset loader gives: a lazily read sequence of gray frames, a camera, ground truth."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..camera import Camera
from ..errors import DatasetError, SetupError, not_found
from ..types import Frame, Trajectory


class Sequence(ABC):
    """A monocular sequence. Frames are read from disk one at a time, never all at once.

    Subclasses set ``name``, ``camera``, ``timestamps`` ((N,) float64 seconds, non-decreasing),
    ``ground_truth`` (a :class:`Trajectory` or None) and implement :meth:`_read_image`.
    """

    name: str
    camera: Camera
    timestamps: np.ndarray
    ground_truth: Trajectory | None = None
    family: str = "folder"  # "TUM", "KITTI", "folder", "video": picks the output formats
    _bit_depth: int | None = None  # of 16-bit images, from the first one read (bit_depth)

    def __len__(self) -> int:
        return len(self.timestamps)

    @abstractmethod
    def _read_image(self, index: int) -> np.ndarray:
        """The raw image of frame ``index`` (gray or colour), or raise DatasetError."""

    def frame(self, index: int) -> Frame:
        """Frame ``index`` as (H, W) uint8 gray, checked against the camera's size."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1} in {self.name}")
        raw = self._read_image(index)
        if raw is not None and raw.dtype == np.uint16 and self._bit_depth is None:
            self._bit_depth = bit_depth(raw)  # the first frame's depth holds for the sequence
        image = to_gray(raw, f"{self.name} frame {index}", self._bit_depth or 16)
        h, w = image.shape
        cam = self.camera
        if (w, h) != (cam.width, cam.height):
            swapped = " (width and height swapped?)" if (h, w) == (cam.width, cam.height) else ""
            raise SetupError(
                f"{self.name} frame {index}: image is {w}x{h}, camera expects "
                f"{cam.width}x{cam.height}{swapped}"
            )
        return Frame(index=index, timestamp=float(self.timestamps[index]), image=image)

    def check_setup(self, tries: int = 10) -> None:
        """The first frame that decodes fits the camera (size) and is an image the VO reads.

        A set-up that can never work (a camera file of another camera, float images) stops
        here, before any frame is processed; a corrupt image is skipped as the run would.

        Raises:
            SetupError: the first readable frame does not fit (the message says how).
            DatasetError: none of the first ``tries`` frames could be read.
        """
        last: DatasetError | None = None
        for index in range(min(len(self), tries)):
            try:
                self.frame(index)
                return
            except SetupError:
                raise
            except DatasetError as exc:
                last = exc
        raise DatasetError(f"{self.name}: none of the first {tries} frames can be read ({last})")

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    def __repr__(self) -> str:
        gt = "with" if self.ground_truth is not None else "without"
        return f"<{type(self).__name__} {self.name}: {len(self)} frames, {gt} ground truth>"


DEPTHS = (8, 10, 12, 14, 16)  # the bit depths cameras write into 16-bit files


def bit_depth(image: np.ndarray) -> int:
    """The bits a 16-bit image uses: the smallest of :data:`DEPTHS` that holds its largest value.

    12-bit data in a 16-bit PNG (values up to 4095) would be nearly black shifted by 8 bits.
    """
    top = int(image.max()) if image.size else 0
    return next(d for d in DEPTHS if top < (1 << d))


def to_gray(image: np.ndarray, what: str, bits: int = 16) -> np.ndarray:
    """Any decoded image (gray, BGR, BGRA; 8 or 16 bit) -> (H, W) uint8 gray.

    Args:
        image: as decoded.
        what: the frame, for messages.
        bits: how many bits a 16-bit image uses (:func:`bit_depth`); they are scaled to 8.
    """
    if image is None:
        raise DatasetError(f"{what}: image could not be decoded")
    if image.dtype == np.uint16:
        image = np.minimum(image >> (bits - 8), 255).astype(np.uint8)
    if image.dtype != np.uint8:
        raise SetupError(
            f"{what}: expected an 8- or 16-bit integer image, got {image.dtype} "
            "(convert float images to 8-bit first)"
        )
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.ndim != 2:
        raise DatasetError(f"{what}: expected a 2-D image, got shape {image.shape}")
    return np.ascontiguousarray(image)


def read_image_file(path: Path) -> np.ndarray:
    """Decode one image file (unchanged depth/channels) or raise DatasetError naming it."""
    if not path.is_file():
        raise DatasetError(not_found(path, "image"))
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise DatasetError(f"image {path} is empty (0 bytes)")
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"image {path} does not decode as an image")
    return image


def read_number_rows(path: Path, min_cols: int, what: str) -> list[tuple[int, list[str]]]:
    """The non-comment rows of a whitespace-separated text file, each with its 1-based line number.

    Args:
        path: the text file ('#' starts a comment line; blank lines are skipped).
        min_cols: rows with fewer fields are rejected.
        what: what the file holds, for messages ("timestamps", "poses").

    Returns:
        [(line_number, fields)], at least one row.

    Raises:
        DatasetError: the file is missing, holds no rows, or a row is too short.
    """
    if not path.is_file():
        raise DatasetError(not_found(path, f"{what} file"))
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.replace(",", " ").split()
            if len(fields) < min_cols:
                raise DatasetError(
                    f"{path}:{lineno}: expected at least {min_cols} fields ({what}), "
                    f"got {len(fields)}: {text[:60]!r}"
                )
            rows.append((lineno, fields))
    if not rows:
        raise DatasetError(f"{path}: no {what} found (the file is empty or all comments)")
    return rows


def parse_floats(path: Path, lineno: int, fields: list[str]) -> np.ndarray:
    """Fields of one row as float64, rejecting non-numbers and NaN/inf with file:line."""
    text = " ".join(fields)[:60]
    try:
        values = np.array([float(x) for x in fields], dtype=np.float64)
    except ValueError:
        raise DatasetError(f"{path}:{lineno}: expected numbers, got {text!r}") from None
    if not np.all(np.isfinite(values)):
        raise DatasetError(f"{path}:{lineno}: NaN or infinite value in {text!r}")
    return values


def check_timestamps(path: Path, linenos: list[int], timestamps: np.ndarray) -> None:
    """Raise DatasetError naming the first line whose timestamp goes backwards."""
    back = np.flatnonzero(np.diff(timestamps) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise DatasetError(
            f"{path}:{linenos[i]}: timestamp {timestamps[i]:.6f} goes backwards "
            f"(previous {timestamps[i - 1]:.6f})"
        )
