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
        # How many replacement candidates detect_distinct describes with the budget, from the
        # previous frame's need (all it may use, until a frame has been seen).
        self._spare_guess = round(config.twin_spare * config.n_features)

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
        and those, the ones with a twin are left out.

        Describing costs an image pyramid per OpenCV call, so the next candidates are described
        in the same call as the budget: as many as the previous frame needed, with a margin.
        Only when a frame needs more than that does a second call describe the missing ones.
        That guess changes the speed, never the keypoints (tested).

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
        in_budget = np.zeros(len(kps), bool)
        in_budget[keep] = True
        rest = np.flatnonzero(~in_budget)
        rest = rest[grid_order(pts[rest], responses[rest], image.shape, c.grid_cell_px)]
        n_spare = min(len(rest), round(c.twin_spare * c.n_features))
        ahead = min(n_spare, self._spare_guess)  # next candidates described with the budget
        described, ids = self._describe_ids(image, kps, np.r_[keep, rest[:ahead]])
        first = described.subset(_level_by_level(ids, described.octaves, in_budget[ids]))
        n_repeated = int(repeated_keypoints(first, c.twin_radius_px, c.twin_hamming).sum())
        n_refill = min(n_repeated, n_spare)
        self._spare_guess = n_refill + n_refill // 2 + 50
        if n_refill == 0:
            return first, 0
        if n_refill > ahead:  # this frame needs more than were described: a second call
            more, more_ids = self._describe_ids(image, kps, rest[ahead:n_refill])
            described, ids = Keypoints.concat(described, more), np.r_[ids, more_ids]
        refill = np.zeros(len(kps), bool)
        refill[rest[:n_refill]] = True
        # Budget first, then its replacements: what describing them in two calls would give.
        both = Keypoints.concat(
            first, described.subset(_level_by_level(ids, described.octaves, refill[ids]))
        )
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

    def _describe_ids(
        self, image: np.ndarray, kps: list, index: np.ndarray
    ) -> tuple[Keypoints, np.ndarray]:
        """``kps[index]`` described, level by level (OpenCV's order), and each one's index."""
        for i in index:
            kps[i].class_id = int(i)  # OpenCV returns them level by level: which was which
        return self._describe(image, [kps[i] for i in index], with_ids=True)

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


def _level_by_level(ids: np.ndarray, octaves: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """Positions of the ``chosen`` keypoints, by pyramid level and then by candidate index.

    The order in which OpenCV describes keypoints given in index order, in one call.
    """
    pick = np.flatnonzero(chosen)
    return pick[np.lexsort((ids[pick], octaves[pick]))]


def grid_order(
    points_xy: np.ndarray, responses: np.ndarray, shape: tuple[int, ...], cell_px: int
) -> np.ndarray:
    """All point indices, each cell's best first, then each cell's second, and so on.

    Within one rank, stronger responses come first; ties are broken by cell, then by index.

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
    weaker = _weaker_first_key(responses)
    # Sort by cell, then by falling response; a stable sort breaks ties by index.
    order = np.argsort((cell << 32) | weaker, kind="stable")
    sorted_cell = cell[order]
    first = np.r_[0, np.flatnonzero(np.diff(sorted_cell)) + 1]
    starts = np.repeat(first, np.diff(np.r_[first, n]))
    rank = np.arange(n) - starts  # 0 for each cell's best, 1 for its second, ...
    return order[np.argsort((rank << 32) | weaker[order], kind="stable")]


def _weaker_first_key(responses: np.ndarray) -> np.ndarray:
    """(N,) int64 in 0..2^32-1 that sorts the float32 responses from strongest to weakest.

    A float's bits, read as an integer, sort like the float once the negative ones are flipped;
    one integer sort key (cell or rank in the high bits) is then twice as fast as a lexsort.
    """
    bits = (np.asarray(responses, np.float32) + np.float32(0)).view(np.int32).astype(np.int64)
    ordered = bits ^ ((bits >> 31) & 0x7FFFFFFF)  # -0.0 became 0.0 above, NaN is not expected
    return (2**31 - 1) - ordered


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


def repeated_keypoints(kps: Keypoints, radius_px: float, max_hamming: int) -> np.ndarray:
    """(N,) bool, True for keypoints with a twin: another keypoint of the same image within
    ``radius_px`` pixels whose descriptor differs in fewer than ``max_hamming`` bits.

    Measured on the synthetic ``sweep_foliage`` frames (benchmarks/RESULTS.md), 20 bits within
    60 px marks about half the keypoints on the carpet and tiles and almost none elsewhere.
    ``max_hamming`` 0 marks none.
    """
    if not radius_px > 0:  # the kernel cuts the image into bands radius_px high
        raise ValueError(f"repeated_keypoints: radius_px must be > 0, got {radius_px}")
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
