"""SynthMaskFilter: the texture filter that never errs, read from a synthetic sequence's masks.

``pyvslam synth`` writes beside every frame ``mask/<timestamp>.png``: 255 where the pixel centre
sees dense or repeated texture (carpet, tiles, ivy, hedges), 0 elsewhere. Dropping the
keypoints that fall on it is what a semantic filter (``ggcm``, ``yolo``) would do if it never
mistook a texture, so a run with it bounds from above what such a filter can gain on the same
clip: an oracle for ablations, not a filter for real data.

    python -m pyvslam run --seq /data/sweep_foliage --filter synth_mask \\
        --filter-arg folder=/data/sweep_foliage

The filter must know which frame it is looking at, so it has the hook's optional
``on_frame(index, timestamp)`` method; the odometry calls it before ``keep`` (and before
``detection_mask``, with ``features.use_detection_mask``, where the budget is spent off the mask).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ...errors import DatasetError, FilterError
from ..tum import read_rgb_list

TIME_TOLERANCE_S = 1e-4  # rgb.txt writes 6 decimals; frames are 1/30 s apart


class SynthMaskFilter:
    """Drops the keypoints whose (rounded) pixel lies on the sequence's dense-texture mask.

    Args:
        folder: a folder written by ``pyvslam synth`` (``rgb.txt`` and ``mask/``). Every frame's
            mask is checked to exist here, before any frame is processed.
    """

    name = "synth_mask"

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        try:
            stamps, images = read_rgb_list(self.folder / "rgb.txt")
        except DatasetError as exc:
            raise FilterError(
                f"synth_mask: {exc}; expected a folder written by `pyvslam synth`"
            ) from None
        masks = [self.folder / "mask" / image.name for image in images]
        missing = [m for m in masks if not m.is_file()]
        if missing:
            raise FilterError(
                f"synth_mask: {self.folder} has no {missing[0]} (and {len(missing) - 1} more "
                "missing); expected mask/<timestamp>.png for every frame of rgb.txt, as "
                "`pyvslam synth` writes"
            )
        self._stamps = stamps
        self._masks = masks
        self._mask_path: Path | None = None  # the current frame's mask file
        self._mask: np.ndarray | None = None  # ... once read
        self._dropped = 0

    @classmethod
    def from_args(cls, args: dict[str, str]) -> SynthMaskFilter:
        """Build from command-line strings: ``folder=<the synth folder>``."""
        unknown = sorted(set(args) - {"folder"})
        if unknown or "folder" not in args:
            raise FilterError(
                f"synth_mask filter takes folder=<the synth folder>, got {sorted(args)}"
            )
        return cls(args["folder"])

    def on_frame(self, index: int, timestamp: float) -> None:
        """Select the mask of the frame about to be filtered (matched by timestamp)."""
        i = int(np.argmin(np.abs(self._stamps - timestamp)))
        if abs(self._stamps[i] - timestamp) > TIME_TOLERANCE_S:
            raise FilterError(
                f"synth_mask: no mask for frame {index} (t = {timestamp:.6f}) in {self.folder}; "
                "is --filter-arg folder the sequence being run?"
            )
        self._mask_path, self._mask = self._masks[i], None

    def _current_mask(self, shape: tuple[int, ...]) -> np.ndarray:
        if self._mask_path is None:
            raise FilterError("synth_mask: keep() before on_frame(); the odometry calls both")
        if self._mask is None:
            path = self._mask_path
            mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if mask is None:
                raise FilterError(f"synth_mask: cannot read {path} as a gray PNG")
            if mask.shape != tuple(shape[:2]):
                raise FilterError(
                    f"synth_mask: {path} is {mask.shape[1]}x{mask.shape[0]}, the image "
                    f"{shape[1]}x{shape[0]}"
                )
            self._mask = mask
        return self._mask

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """(N,) bool: False where the keypoint's rounded pixel is on the mask."""
        mask = self._current_mask(image.shape)
        h, w = mask.shape
        x = np.clip(np.rint(points_xy[:, 0]).astype(np.int64), 0, w - 1)
        y = np.clip(np.rint(points_xy[:, 1]).astype(np.int64), 0, h - 1)
        keep = mask[y, x] == 0
        self._dropped = int(len(keep) - keep.sum())
        return keep

    def detection_mask(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8: 0 on the dense texture (nothing is detected there), 255 elsewhere."""
        return np.where(self._current_mask(image.shape) > 0, 0, 255).astype(np.uint8)

    def stats(self) -> dict:
        """The last frame's ``{"dropped": int}``."""
        return {"dropped": self._dropped}

    def __repr__(self) -> str:
        return f"SynthMaskFilter(folder={str(self.folder)!r})"
