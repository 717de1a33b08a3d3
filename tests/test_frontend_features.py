"""ORB detection spread over the grid."""

from __future__ import annotations

import cv2
import numpy as np

from pyvslam.config import FeatureConfig
from pyvslam.frontend.features import OrbExtractor, spread_over_grid


def _per_cell(points: np.ndarray, cell: int, cols: int) -> np.ndarray:
    idx = (points[:, 1] // cell).astype(int) * cols + (points[:, 0] // cell).astype(int)
    return np.bincount(idx)


def test_grid_takes_each_cells_best_before_any_second():
    rng = np.random.default_rng(0)
    # 900 strong points crowded into cell 0 of a 10x10 grid, one weak point in each other cell.
    crowd = rng.uniform(0, 31, (900, 2))
    lattice = np.array([(16 + 32 * (c % 10), 16 + 32 * (c // 10)) for c in range(1, 100)], float)
    pts = np.r_[crowd, lattice]
    resp = np.r_[rng.uniform(5, 10, 900), np.full(99, 1.0)]
    keep = spread_over_grid(pts, resp, (320, 320), 32, budget=150)
    assert len(keep) == 150
    assert set(range(900, 999)) <= set(keep.tolist())  # every weak lone point survives
    crowd_kept = keep[keep < 900]
    assert len(crowd_kept) == 51
    # ... and the crowd's share is its 51 strongest.
    assert np.array_equal(np.sort(crowd_kept), np.sort(np.argsort(-resp[:900])[:51]))


def test_grid_keeps_the_strongest_within_a_cell():
    pts = np.array([[5.0, 5.0], [6.0, 6.0], [7.0, 7.0]])
    keep = spread_over_grid(pts, np.array([1.0, 3.0, 2.0]), (64, 64), 32, budget=1)
    assert keep.tolist() == [1]


def test_extractor_spreads_features_more_evenly_than_plain_orb():
    rng = np.random.default_rng(1)
    # Strong texture on the left fifth (a "tree"), faint texture everywhere else.
    img = (128 + rng.normal(0, 10, (370, 1226))).clip(0, 255).astype(np.uint8)
    img[:, :240] = rng.integers(0, 255, (370, 240), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (3, 3), 0)
    cfg = FeatureConfig(n_features=1000, fill_empty_cells=True)
    kps = OrbExtractor(cfg).detect(img)
    plain = cv2.ORB_create(nfeatures=1000, fastThreshold=cfg.fast_threshold).detect(img)
    plain_xy = np.array([k.pt for k in plain])
    assert len(kps) <= 1000
    assert kps.descriptors.shape == (len(kps), 32)
    assert np.mean(kps.points_xy[:, 0] < 240) < np.mean(plain_xy[:, 0] < 240) - 0.2
    cols = int(np.ceil(1226 / cfg.grid_cell_px))
    ours = _per_cell(kps.points_xy, cfg.grid_cell_px, cols).max()
    theirs = _per_cell(plain_xy, cfg.grid_cell_px, cols).max()
    assert ours < theirs / 2


def test_grid_bounds_keypoints_per_cell_on_a_real_frame(shared_data):
    img = cv2.imread(
        str(shared_data / "KITTI/sequences/07/image_0/000000.png"), cv2.IMREAD_GRAYSCALE
    )
    cfg = FeatureConfig()
    kps = OrbExtractor(cfg).detect(img)
    plain = cv2.ORB_create(
        nfeatures=cfg.n_features,
        scaleFactor=cfg.scale_factor,
        nlevels=cfg.n_levels,
        edgeThreshold=cfg.edge_threshold,
    ).detect(img)
    cols = int(np.ceil(img.shape[1] / cfg.grid_cell_px))
    ours = _per_cell(kps.points_xy, cfg.grid_cell_px, cols)
    theirs = _per_cell(np.array([k.pt for k in plain]), cfg.grid_cell_px, cols)
    assert len(kps) == cfg.n_features
    assert ours.max() < 0.6 * theirs.max()
    assert np.count_nonzero(ours) >= np.count_nonzero(theirs)


def test_blank_image_gives_no_keypoints():
    kps = OrbExtractor(FeatureConfig()).detect(np.zeros((240, 320), np.uint8))
    assert len(kps) == 0
