"""Region labels: boxes over areas of one GGCM-E class, from every keypoint's own patch.

The paper labels a frame with one box per semantic patch, and semantic patches exist only at
RANSAC inliers (:mod:`semantic_filter.patches`). A detector trained on those is told that a
textured area with no inlier is background, so a box it puts there counts as a false positive,
and the boxes it learns are the size of one patch. The filter, though, needs something else: to
cover every *keypoint* whose patch is of the dropped class.

Region labels give it that target:

1. every keypoint the odometry would detect (ORB over the grid, :class:`OrbExtractor`) gets the
   class of its own n x n patch (:func:`keypoint_classes`);
2. a grid of ``cell`` x ``cell`` pixel cells is laid over the image; a cell takes the class most
   of its keypoints have, if at least ``min_points`` fall in it and that class holds at least
   ``min_share`` of them; cells whose majority is class 0 (no texture) or with too few
   keypoints take none (:func:`cell_classes`);
3. neighbouring cells of one class are merged into rectangles, greedily in reading order
   (:func:`merge_cells`), so every box covers cells of a single class and no two boxes overlap.

A region box of class 6 therefore says "the keypoints here are mostly class 6", which is the
question the filter asks of the detector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ggcm import ggcm_classes, ggcm_e_at

#: Cell side in pixels: about one patch (n = 33) and 4-5 keypoints of a 2000-keypoint KITTI frame.
CELL_PX = 32


def odometry_extractor(n_features: int = 2000):
    """The odometry's own keypoint detector (ORB over its grid, default settings): the labels
    and the scores are about the keypoints the odometry detects, so they come from its code."""
    from pyvslam.config import FeatureConfig
    from pyvslam.frontend.features import OrbExtractor

    return OrbExtractor(FeatureConfig(n_features=n_features))


def keypoint_classes(
    image: np.ndarray, extractor, n: int = 33, l: int = 16, th: float = 0.25
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The keypoints of one image with their patch's GGCM-E count and Eq. 11 class.

    Args:
        image: (H, W) uint8 gray.
        extractor: anything with ``detect(image).points_xy`` (the odometry's ``OrbExtractor``).
        n, l, th: patch side, regions per patch, energy threshold.

    Returns:
        ``(xy, ggcm, cls)``: (N, 2) float64 pixels, (N,) counts 0..l, (N,) classes 0..C.
    """
    xy = np.asarray(extractor.detect(image).points_xy, dtype=np.float64).reshape(-1, 2)
    ggcm = ggcm_e_at(image, xy, n, l, th)
    return xy, ggcm, ggcm_classes(ggcm, l)


def cell_classes(
    xy: np.ndarray,
    ids: np.ndarray,
    width: int,
    height: int,
    cell: int = CELL_PX,
    min_points: int = 2,
    min_share: float = 0.5,
) -> np.ndarray:
    """The class id of each grid cell, -1 where no class holds it.

    Args:
        xy: (N, 2) keypoint pixels, in the image whose cells are wanted.
        ids: (N,) YOLO class id of each keypoint, -1 for class 0 (no texture).
        width, height: image size; the last row and column of cells may be narrower.
        cell: cell side in pixels.
        min_points: a cell with fewer keypoints takes no class.
        min_share: the majority must hold at least this share of the cell's keypoints.

    Returns:
        (ceil(height / cell), ceil(width / cell)) int64; -1 also where class 0 is the majority.
    """
    rows, cols = -(-height // cell), -(-width // cell)
    grid = np.full((rows, cols), -1, dtype=np.int64)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    ids = np.asarray(ids, dtype=np.int64)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
    if not inside.any():
        return grid
    r = (xy[inside, 1] // cell).astype(np.int64)
    c = (xy[inside, 0] // cell).astype(np.int64)
    shifted = ids[inside] + 1  # class 0 (id -1) becomes 0, so bincount can count it
    n_ids = int(shifted.max()) + 1
    counts = np.zeros((rows * cols, n_ids), dtype=np.int64)
    np.add.at(counts, (r * cols + c, shifted), 1)
    total = counts.sum(axis=1)
    best = counts.argmax(axis=1)  # ties go to the lower class
    held = (total >= min_points) & (counts.max(axis=1) >= min_share * np.maximum(total, 1))
    flat = np.where(held, best - 1, -1)
    return flat.reshape(rows, cols)


def merge_cells(grid: np.ndarray) -> list[tuple[int, int, int, int, int]]:
    """Rectangles of equal-class cells, greedily: ``(id, row0, col0, row1, col1)``, inclusive.

    In reading order, each cell not yet covered starts a rectangle that grows right while the
    next cell has its class, then down while the whole next row segment has it. Every cell with
    a class (>= 0) ends in exactly one rectangle; the rectangles never overlap.
    """
    rows, cols = grid.shape
    used = np.zeros(grid.shape, dtype=bool)
    rects = []
    for r in range(rows):
        for c in range(cols):
            k = grid[r, c]
            if k < 0 or used[r, c]:
                continue
            c1 = c
            while c1 + 1 < cols and grid[r, c1 + 1] == k and not used[r, c1 + 1]:
                c1 += 1
            r1 = r
            while (
                r1 + 1 < rows
                and (grid[r1 + 1, c : c1 + 1] == k).all()
                and not used[r1 + 1, c : c1 + 1].any()
            ):
                r1 += 1
            used[r : r1 + 1, c : c1 + 1] = True
            rects.append((int(k), r, c, r1, c1))
    return rects


def region_rows(
    xy: np.ndarray, ids: np.ndarray, width: int, height: int, cell: int = CELL_PX, **rule
) -> np.ndarray:
    """YOLO label rows ``class cx cy w h`` (normalized) of the region boxes of one image.

    ``rule`` takes ``min_points`` and ``min_share`` of :func:`cell_classes`.
    """
    rects = merge_cells(cell_classes(xy, ids, width, height, cell, **rule))
    if not rects:
        return np.zeros((0, 5), dtype=np.float64)
    k, r0, c0, r1, c1 = (np.array(v, dtype=np.float64) for v in zip(*rects))
    x1, y1 = c0 * cell, r0 * cell
    x2, y2 = np.minimum((c1 + 1) * cell, width), np.minimum((r1 + 1) * cell, height)
    return np.column_stack(
        [k, (x1 + x2) / 2 / width, (y1 + y2) / 2 / height, (x2 - x1) / width, (y2 - y1) / height]
    )


def window_rows(
    xy: np.ndarray, ids: np.ndarray, window: tuple[int, int, int, int], cell: int = CELL_PX, **rule
) -> np.ndarray:
    """:func:`region_rows` of a window ``(x0, y0, w, h)`` of the image (a tile), in its frame."""
    x0, y0, w, h = window
    return region_rows(np.asarray(xy, dtype=np.float64) - [x0, y0], ids, w, h, cell, **rule)


@dataclass(frozen=True)
class KeypointScore:
    """How a filter's drops agree with the direct GGCM-E classes, keypoint by keypoint.

    ``tp``: dropped and of a target class; ``fp``: dropped, not a target; ``fn``: a target kept;
    ``tn``: neither. Precision is the share of the drops that are targets, recall the share of
    the targets dropped (NaN where the denominator is 0).
    """

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def __add__(self, other: KeypointScore) -> KeypointScore:
        return KeypointScore(self.tp + other.tp, self.fp + other.fp,
                             self.fn + other.fn, self.tn + other.tn)

    @classmethod
    def of(cls, dropped: np.ndarray, target: np.ndarray) -> KeypointScore:
        """Counts from two (N,) bool arrays: what was dropped, what is of a target class."""
        d, t = np.asarray(dropped, dtype=bool), np.asarray(target, dtype=bool)
        return cls(int((d & t).sum()), int((d & ~t).sum()), int((~d & t).sum()),
                   int((~d & ~t).sum()))

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else float("nan")

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else float("nan")

    def to_json(self) -> dict:
        return {"tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn,
                "precision": round(self.precision, 4), "recall": round(self.recall, 4)}


def score_filter(
    flt,
    frames,
    extractor,
    targets: tuple[int, ...] = (6,),
    n: int = 33,
    l: int = 16,
    th: float = 0.25,
) -> KeypointScore:
    """How a keypoint filter's drops agree with the direct GGCM-E classes over some frames.

    Each frame's keypoints (``extractor``, the odometry's ORB) are given to ``flt.keep`` as the
    odometry gives them; a keypoint is a target when its own patch's class (n, l, th) is in
    ``targets`` (paper classes, 6 for the six-class filter).

    Args:
        flt: a filter with ``keep(image, points_xy, sizes)`` (``YoloFilter``).
        frames: ``(index, (H, W) uint8 gray)`` pairs.
    """
    total = KeypointScore()
    for _, image in frames:
        xy, _, cls = keypoint_classes(image, extractor, n, l, th)
        kept = flt.keep(image, xy.astype(np.float32), np.full(len(xy), 31.0, np.float32))
        total = total + KeypointScore.of(~np.asarray(kept, dtype=bool), np.isin(cls, targets))
    return total
