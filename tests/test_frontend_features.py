"""ORB detection spread over the grid."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from pyvslam.config import FeatureConfig
from pyvslam.frontend._kernels import nearest_twin
from pyvslam.frontend.features import OrbExtractor, repeated_keypoints, spread_over_grid
from pyvslam.types import Keypoints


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


def _brute_force_twin(xy: np.ndarray, desc: np.ndarray, radius: float) -> np.ndarray:
    """The nearest-twin distance by comparing every pair (the reference for the kernel)."""
    bits = np.unpackbits(desc, axis=1).astype(np.int64)
    ham = (bits[:, None, :] != bits[None, :, :]).sum(axis=2)
    d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)
    ham[(d2 > radius**2) | np.eye(len(xy), dtype=bool)] = 256
    return ham.min(axis=1)


def _keypoints(xy: np.ndarray, desc: np.ndarray) -> Keypoints:
    n = len(xy)
    return Keypoints(
        points_xy=np.asarray(xy, np.float32),
        sizes=np.full(n, 31, np.float32),
        octaves=np.zeros(n, np.int32),
        angles=np.zeros(n, np.float32),
        responses=np.ones(n, np.float32),
        descriptors=np.asarray(desc, np.uint8),
    )


def test_nearest_twin_equals_all_pairs():
    rng = np.random.default_rng(3)
    # Few descriptor values so that close twins exist; integer pixels so that some pairs lie
    # exactly on the radius (which counts as inside) and many share a band edge.
    xy = rng.integers(0, 200, size=(400, 2)).astype(np.float64)
    desc = rng.integers(0, 256, size=(6, 32), dtype=np.uint8)[rng.integers(0, 6, 400)]
    desc[rng.random((400, 32)) < 0.05] ^= 1
    for radius in (5.0, 20.0, 60.0, 300.0):
        got = nearest_twin(xy[:, 0].copy(), xy[:, 1].copy(), desc, radius)
        np.testing.assert_array_equal(got, _brute_force_twin(xy, desc, radius))


def test_repeated_keypoints_marks_close_twins_only():
    rng = np.random.default_rng(0)
    desc = rng.integers(0, 256, size=(4, 32), dtype=np.uint8)
    desc[1] = desc[0]
    desc[1, 0] ^= 0b111  # 3 bits from keypoint 0
    desc[3] = desc[2]  # identical to keypoint 2, but 100 px away
    xy = np.array([[10, 10], [40, 50], [200, 10], [300, 10]], np.float64)
    kps = _keypoints(xy, desc)
    np.testing.assert_array_equal(repeated_keypoints(kps, 60, 20), [True, True, False, False])
    np.testing.assert_array_equal(repeated_keypoints(kps, 120, 20), [True, True, True, True])
    np.testing.assert_array_equal(repeated_keypoints(kps, 60, 3), [False] * 4)  # 3 is not < 3
    assert not repeated_keypoints(kps, 120, 0).any()  # 0 bits: the check is off
    assert len(repeated_keypoints(kps.subset(np.zeros(4, bool)), 60, 20)) == 0


def test_tiles_repeat_and_a_photo_does_not():
    """ORB on a tiled image: most keypoints have twins; on the demo KITTI frame, few."""
    tile = np.random.default_rng(1).integers(0, 256, size=(8, 8)).astype(np.uint8)
    tile = cv2.resize(tile, (24, 24), interpolation=cv2.INTER_NEAREST)
    tiled = np.tile(tile, (20, 27))[:480, :640]
    cfg = FeatureConfig()
    kps = OrbExtractor(cfg).detect(tiled)
    tiles = repeated_keypoints(kps, cfg.twin_radius_px, cfg.twin_hamming).mean()
    from pyvslam.datasets import open_sequence

    photo = OrbExtractor(cfg).detect(open_sequence("demo").frame(0).image)
    street = repeated_keypoints(photo, cfg.twin_radius_px, cfg.twin_hamming).mean()
    assert len(kps) > 500 and tiles > 0.8
    assert street < 0.1


def test_detect_distinct_leaves_out_twins_and_refills_the_budget():
    from pyvslam.datasets import open_sequence

    cfg = FeatureConfig()
    image = open_sequence("demo").frame(0).image
    plain = OrbExtractor(cfg).detect(image)
    kps, n_repeated = OrbExtractor(cfg).detect_distinct(image)
    first_choice = repeated_keypoints(plain, cfg.twin_radius_px, cfg.twin_hamming)
    assert n_repeated >= first_choice.sum() > 0  # twins among the spare ones count too
    # the next candidates took the repeated ones' places (those with twins of their own did not)
    assert cfg.n_features - first_choice.sum() < len(kps) <= cfg.n_features
    assert len(kps) == cfg.n_features + first_choice.sum() - n_repeated
    assert not repeated_keypoints(kps, cfg.twin_radius_px, cfg.twin_hamming).any()
    off = dataclasses.replace(cfg, twin_hamming=0)
    same, none = OrbExtractor(off).detect_distinct(image)
    assert none == 0
    np.testing.assert_array_equal(same.points_xy, plain.points_xy)


def _two_calls(ex: OrbExtractor, image: np.ndarray) -> tuple[Keypoints, int]:
    """detect_distinct written plainly: describe the budget, then describe its replacements."""
    c = ex.config
    kps, pts = ex.candidates(image, None)
    keep = ex._spread(kps, pts, image.shape, c.n_features)
    first = ex._describe(image, [kps[i] for i in keep])
    n_repeated = int(repeated_keypoints(first, c.twin_radius_px, c.twin_hamming).sum())
    if n_repeated == 0:
        return first, 0
    rest = np.setdiff1d(np.arange(len(kps)), keep)
    pick = rest[ex._spread([kps[i] for i in rest], pts[rest], image.shape, n_repeated)]
    more = ex._describe(image, [kps[i] for i in pick])
    both = Keypoints.concat(first, more)
    twin = repeated_keypoints(both, c.twin_radius_px, c.twin_hamming)
    return both.subset(~twin), int(twin.sum())


def test_detect_distinct_equals_describing_in_two_calls():
    """One OpenCV call for the budget and the spare candidates, same keypoints in the same order."""
    from pyvslam.datasets import open_sequence

    seq = open_sequence("demo")
    ex = OrbExtractor(FeatureConfig())
    for i in (0, 33, 66, 99):
        got, n_got = ex.detect_distinct(seq.frame(i).image)
        want, n_want = _two_calls(ex, seq.frame(i).image)
        assert n_got == n_want > 0
        _assert_same(got, want)


def _assert_same(got: Keypoints, want: Keypoints) -> None:
    for field in dataclasses.fields(Keypoints):
        np.testing.assert_array_equal(getattr(got, field.name), getattr(want, field.name))


def test_the_spare_guess_changes_nothing_but_the_number_of_calls(monkeypatch):
    """Describing fewer replacements with the budget than a frame needs costs a second call."""
    from pyvslam.datasets import open_sequence

    image = open_sequence("demo").frame(0).image
    ex = OrbExtractor(FeatureConfig())
    want, n_want = _two_calls(ex, image)
    c = ex.config
    n_first = int(repeated_keypoints(ex.detect(image), c.twin_radius_px, c.twin_hamming).sum())
    calls = []
    describe = OrbExtractor._describe_ids
    monkeypatch.setattr(
        OrbExtractor, "_describe_ids", lambda self, *a: calls.append(len(a[2])) or describe(self, *a)
    )
    for guess, n_calls in ((0, 2), (n_first - 1, 2), (n_first, 1), (5000, 1)):
        calls.clear()
        ex._spare_guess = guess
        got, n_got = ex.detect_distinct(image)
        assert n_got == n_want and len(calls) == n_calls
        _assert_same(got, want)
    assert ex._spare_guess == n_first + n_first // 2 + 50  # the next frame's guess


def test_grid_order_equals_a_lexsort():
    """The one-key sorts give the order of sorting by (rank in cell, falling response, cell,
    index)."""
    from pyvslam.frontend.features import grid_order

    rng = np.random.default_rng(3)
    pts = (rng.random((3000, 2)) * [300, 200]).astype(np.float32)
    resp = np.round(rng.normal(0, 1, 3000), 1).astype(np.float32)  # ties, negatives
    resp[:20] = -0.0
    resp[20:40] = 0.0
    cell = (pts[:, 1] // 32).astype(np.int64) * 10 + (pts[:, 0] // 32).astype(np.int64)
    by_cell = np.lexsort((np.arange(3000), -resp, cell))
    rank = np.empty(3000, np.int64)
    for c in np.unique(cell):
        rank[by_cell[cell[by_cell] == c]] = np.arange((cell == c).sum())
    want = np.lexsort((np.arange(3000), cell, -resp, rank))
    np.testing.assert_array_equal(grid_order(pts, resp, (200, 300), 32), want)
