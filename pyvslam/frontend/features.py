"""ORB features over a scale pyramid, spread evenly over the image.

OpenCV's ORB keeps the strongest corners of each pyramid level, which on a street scene puts
most of them on one tree. We ask it for several times the budget and then keep the best few per
grid cell (ranked within the cell, then by response), so every textured part of the image gets
its share before any cell gets a second helping.

On a carpet, tiles or a brick wall the same corner repeats every few pixels, and its ORB
descriptor with it: a match there is as likely to be the neighbouring copy as the true point,
and a map triangulated from such matches shrinks or stretches the trajectory. A keypoint whose
descriptor has a near twin close by in the same image (:func:`repeated_keypoints`) is
therefore not used, before any matching: the same test that Lowe's ratio applies between two
images, applied inside one.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ..config import FeatureConfig
from ..types import Keypoints
from ._kernels import nearest_twin

log = logging.getLogger(__name__)


class OrbExtractor:
    """Detect and describe ORB keypoints with an even spatial spread.

    Args:
        config: pyramid, budget and grid settings.
    """

    def __init__(self, config: FeatureConfig) -> None:
        self.config = config
        self._orb = self._make_orb(config.fast_threshold)
        self._orb_low = self._make_orb(config.min_fast_threshold)  # for low-contrast images

    def _make_orb(self, fast_threshold: int) -> cv2.ORB:
        c = self.config
        return cv2.ORB_create(
            nfeatures=c.n_features * c.oversample,
            scaleFactor=c.scale_factor,
            nlevels=c.n_levels,
            edgeThreshold=c.edge_threshold,
            patchSize=31,
            fastThreshold=fast_threshold,
        )

    def detect(self, image: np.ndarray, mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of one gray image.

        Args:
            image: (H, W) uint8 gray.
            mask: optional (H, W) uint8, 0 where nothing may be detected.
        Returns:
            At most ``n_features`` keypoints, spread over the grid.
        """
        kps, pts = self.candidates(image, mask)
        keep = self._spread(kps, pts, image.shape, self.config.n_features)
        return self._describe(image, [kps[i] for i in keep])

    def detect_distinct(
        self,
        image: np.ndarray,
        mask: np.ndarray | None = None,
        corners: tuple[list, np.ndarray] | None = None,
    ) -> tuple[Keypoints, int]:
        """Like :meth:`detect`, without the keypoints of repeated texture.

        The keypoints with a near twin (:func:`repeated_keypoints`, settings ``twin_radius_px``
        and ``twin_hamming``) are set aside and their share of the budget goes, once, to the
        grid's next candidates (at most ``twin_spare`` of the budget); of the budget's keypoints
        and those, the ones with a twin are left out. The next candidates are described in the
        same OpenCV call as the budget's, which builds the image pyramid once.

        Args:
            image, mask: as for :meth:`detect`.
            corners: what :meth:`candidates` returned for this image and mask, when a worker
                thread found them already.
        Returns:
            (keypoints, how many were left out as repeated).
        """
        c = self.config
        kps, pts = corners if corners is not None else self.candidates(image, mask)
        if len(kps) == 0:
            return Keypoints.empty(), 0
        responses = np.array([k.response for k in kps], np.float32)  # read once, used twice
        keep = spread_over_grid(pts, responses, image.shape, c.grid_cell_px, c.n_features)
        if c.twin_hamming <= 0:
            return self._describe(image, [kps[i] for i in keep]), 0
        is_rest = np.ones(len(kps), bool)
        is_rest[keep] = False
        rest = np.flatnonzero(is_rest)
        n_spare = min(len(rest), round(c.twin_spare * c.n_features))
        rest_rank = np.empty(len(rest), np.int64)  # each one's place in the grid order of the rest
        rest_order = grid_order(pts[rest], responses[rest], image.shape, c.grid_cell_px)
        rest_rank[rest_order] = np.arange(len(rest))
        spare = np.flatnonzero(rest_rank < n_spare)  # into rest, ascending
        chosen = np.r_[keep, rest[spare]]
        for position, i in enumerate(chosen):
            kps[i].class_id = position  # OpenCV returns them level by level: which was which
        described, position = self._describe(image, [kps[i] for i in chosen], with_ids=True)
        # Back in the order two separate calls would give (budget first, each level by level).
        refill = position >= len(keep)
        order = np.lexsort((position, described.octaves, refill))
        described, position, refill = described.subset(order), position[order], refill[order]
        first = described.subset(~refill)
        n_repeated = int(repeated_keypoints(first, c.twin_radius_px, c.twin_hamming).sum())
        if n_repeated == 0:
            return first, 0
        next_rank = np.full(len(position), len(rest), np.int64)
        next_rank[refill] = rest_rank[spare[position[refill] - len(keep)]]
        both = described.subset(~refill | (next_rank < n_repeated))
        twin = repeated_keypoints(both, c.twin_radius_px, c.twin_hamming)
        return both.subset(~twin), int(twin.sum())

    def candidates(self, image: np.ndarray, mask: np.ndarray | None) -> tuple[list, np.ndarray]:
        """ORB's corners (several times the budget) and their (N, 2) pixel positions.

        The part of detection that reads only the image: :func:`~pyvslam.odometry.prepared_frames`
        runs it in the thread that decodes the images.
        """
        kps = list(self._orb.detect(image, mask))
        if len(kps) < self.config.n_features:
            # Low contrast, or a detection mask: lower the FAST threshold (as ORB-SLAM does)
            # so the budget is still spent, inside the allowed region.
            kps = list(self._orb_low.detect(image, mask))
        pts = cv2.KeyPoint_convert(kps).reshape(-1, 2) if kps else np.zeros((0, 2), np.float32)
        # Cells the strong threshold left empty get a second pass at the low threshold, as
        # ORB-SLAM does per cell: faint texture (road, walls) then gets its share too.
        empty = (
            self._empty_cells_mask(pts, image.shape, mask) if self.config.fill_empty_cells else None
        )
        if empty is not None:
            kps += list(self._orb_low.detect(image, empty))
            pts = cv2.KeyPoint_convert(kps).reshape(-1, 2) if kps else pts
        return kps, pts

    def _spread(self, kps: list, pts: np.ndarray, shape: tuple[int, ...], budget: int) -> np.ndarray:
        if len(kps) == 0:
            return np.zeros(0, np.int64)
        responses = np.array([k.response for k in kps], np.float32)
        return spread_over_grid(pts, responses, shape, self.config.grid_cell_px, budget)

    def _describe(self, image: np.ndarray, kps: list, with_ids: bool = False):
        """Keypoints with descriptors (and, ``with_ids``, the (N,) class_id of each)."""
        # Describing only the kept ones halves the cost; ORB drops none of them (the detector
        # already kept clear of the border), but we re-read the list it returns to be sure.
        out, desc = self._orb.compute(image, kps) if kps else ((), None)
        if desc is None or len(out) == 0:
            return (Keypoints.empty(), np.zeros(0, np.int64)) if with_ids else Keypoints.empty()
        if with_ids:
            return _to_keypoints(out, desc), np.array([k.class_id for k in out], np.int64)
        return _to_keypoints(out, desc)

    def _empty_cells_mask(
        self, pts: np.ndarray, shape: tuple[int, ...], mask: np.ndarray | None
    ) -> np.ndarray | None:
        """(H, W) uint8 mask of the grid cells holding no keypoint, or None if there are none."""
        cell = self.config.grid_cell_px
        h, w = shape[:2]
        rows, cols = int(np.ceil(h / cell)), int(np.ceil(w / cell))
        counts = np.zeros(rows * cols, np.int64)
        if len(pts):
            idx = (pts[:, 1] // cell).astype(np.int64) * cols + (pts[:, 0] // cell).astype(np.int64)
            counts = np.bincount(np.clip(idx, 0, rows * cols - 1), minlength=rows * cols)
        empty = (counts == 0).reshape(rows, cols)
        if not empty.any():
            return None
        out = np.repeat(np.repeat(empty.astype(np.uint8) * 255, cell, 0), cell, 1)[:h, :w]
        if mask is not None:
            out = np.where(mask > 0, out, 0).astype(np.uint8)
        return np.ascontiguousarray(out)


def _to_keypoints(kps: tuple, desc: np.ndarray) -> Keypoints:
    pts = cv2.KeyPoint_convert(kps).reshape(-1, 2).astype(np.float32)
    meta = np.array([(k.size, k.octave, k.angle, k.response) for k in kps], np.float32)
    return Keypoints(
        points_xy=pts,
        sizes=meta[:, 0].copy(),
        octaves=meta[:, 1].astype(np.int32),
        angles=meta[:, 2].copy(),
        responses=meta[:, 3].copy(),
        descriptors=np.ascontiguousarray(desc, dtype=np.uint8),
    )


def grid_order(
    points_xy: np.ndarray, responses: np.ndarray, shape: tuple[int, ...], cell_px: int
) -> np.ndarray:
    """All point indices, each cell's best first, then each cell's second, and so on.

    Within one rank, stronger responses come first; ties are broken by index (stable).

    Args:
        points_xy: (N, 2) pixels.
        responses: (N,) detector responses (higher is better).
        shape: image (H, W).
        cell_px: grid cell size in pixels.
    Returns:
        (N,) int64 indices in that order.
    """
    n = len(points_xy)
    cols = int(np.ceil(shape[1] / cell_px))
    cx = np.clip((points_xy[:, 0] // cell_px).astype(np.int64), 0, cols - 1)
    cy = (points_xy[:, 1] // cell_px).astype(np.int64)
    cell = cy * cols + cx
    # Sort by cell, then by falling response; ties broken by index so the result is stable.
    order = np.lexsort((np.arange(n), -responses, cell))
    sorted_cell = cell[order]
    first = np.r_[0, np.flatnonzero(np.diff(sorted_cell)) + 1]
    starts = np.repeat(first, np.diff(np.r_[first, n]))
    rank = np.arange(n) - starts  # 0 for each cell's best, 1 for its second, ...
    return order[np.lexsort((np.arange(n), -responses[order], rank))]


def spread_over_grid(
    points_xy: np.ndarray, responses: np.ndarray, shape: tuple[int, ...], cell_px: int, budget: int
) -> np.ndarray:
    """Indices of at most ``budget`` points, taking each cell's best before any cell's second.

    Args:
        points_xy: (N, 2) pixels.
        responses: (N,) detector responses (higher is better).
        shape: image (H, W).
        cell_px: grid cell size in pixels.
        budget: how many to keep.
    Returns:
        (K,) int64 indices, sorted ascending (so the order of keypoints stays the detector's).
    """
    if len(points_xy) <= budget:
        return np.arange(len(points_xy))
    return np.sort(grid_order(points_xy, responses, shape, cell_px)[:budget])


def level_sigma(octaves: np.ndarray, scale_factor: float) -> np.ndarray:
    """(N,) pixel standard deviation of a keypoint's position, growing with its pyramid level."""
    return np.power(scale_factor, octaves.astype(np.float64))


def repeated_keypoints(kps: Keypoints, radius_px: float, max_hamming: int) -> np.ndarray:
    """(N,) bool, True for keypoints with a twin: another keypoint of the same image within
    ``radius_px`` pixels whose descriptor differs in fewer than ``max_hamming`` bits.

    Measured on the synthetic ``sweep_foliage`` frames (benchmarks/RESULTS.md), 20 bits within
    60 px marks about half the keypoints on the carpet and tiles and almost none elsewhere.
    ``max_hamming`` 0 marks none.
    """
    n = len(kps)
    if n < 2 or max_hamming <= 0:
        return np.zeros(n, bool)
    xy = kps.points_xy.astype(np.float64)
    twin = nearest_twin(
        np.ascontiguousarray(xy[:, 0]),
        np.ascontiguousarray(xy[:, 1]),
        np.ascontiguousarray(kps.descriptors),
        float(radius_px),
    )
    return twin < max_hamming
