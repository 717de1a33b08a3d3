"""Region labels (boxes over areas of one class), the split by blocks, keypoint-level scores."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from semantic_filter.yolo_dataset import DatasetBuildError, build_dataset, split_by_block
from semantic_filter.yolo_onnx import DEFAULT_MODEL
from semantic_filter.yolo_regions import (
    KeypointScore,
    cell_classes,
    merge_cells,
    region_rows,
    score_filter,
    window_rows,
)


def test_a_cell_takes_the_class_most_of_its_keypoints_have():
    # 4 cells of 10 px on a 20 x 20 image: (0,0) three of id 5 and one of id 2; (0,1) one
    # keypoint only; (1,0) a tie of ids 1 and 3 at 50 %; (1,1) class 0 (id -1) in the majority.
    xy = np.array([[1, 1], [2, 2], [3, 3], [4, 4], [15, 5],
                   [2, 12], [3, 13], [12, 12], [13, 13], [14, 14]], dtype=float)
    ids = np.array([5, 5, 5, 2, 4, 1, 3, -1, -1, 0])
    grid = cell_classes(xy, ids, 20, 20, cell=10)
    assert grid.tolist() == [[5, -1], [1, -1]]  # a 50 % tie goes to the lower class
    strict = cell_classes(xy, ids, 20, 20, cell=10, min_share=0.6)
    assert strict.tolist() == [[5, -1], [-1, -1]]
    assert cell_classes(xy, ids, 20, 20, cell=10, min_points=4).tolist() == [[5, -1], [-1, -1]]
    # cells at the edge are narrower: 25 px at 10 px cells is 3 columns
    assert cell_classes(xy, ids, 25, 20, cell=10).shape == (2, 3)


def test_cells_of_one_class_merge_into_rectangles_that_cover_them_once():
    grid = np.array([
        [5, 5, 5, -1],
        [5, 5, 2, 2],
        [5, 5, 2, 2],
    ])
    rects = merge_cells(grid)
    assert rects == [(5, 0, 0, 0, 2), (5, 1, 0, 2, 1), (2, 1, 2, 2, 3)]
    covered = np.full(grid.shape, -1)
    for k, r0, c0, r1, c1 in rects:
        assert (covered[r0 : r1 + 1, c0 : c1 + 1] == -1).all()  # no overlap
        assert (grid[r0 : r1 + 1, c0 : c1 + 1] == k).all()  # one class per box
        covered[r0 : r1 + 1, c0 : c1 + 1] = k
    assert (covered == grid).all()  # every labelled cell, and nothing else


def test_region_rows_are_normalized_and_clipped_to_the_image():
    xy = np.array([[1, 1], [2, 2], [21, 1], [22, 2]], dtype=float)  # cells (0,0) and (0,2)
    rows = region_rows(xy, np.array([5, 5, 3, 3]), 25, 10, cell=10)
    # the second box is the last, narrower column: x 20..25
    assert np.allclose(rows, [[5, 0.2, 0.5, 0.4, 1.0], [3, 22.5 / 25, 0.5, 0.2, 1.0]])
    # a window moves the points into its own frame first
    win = window_rows(xy, np.array([5, 5, 3, 3]), (20, 0, 10, 10), cell=10)
    assert np.allclose(win, [[3, 0.5, 0.5, 1.0, 1.0]])
    assert region_rows(xy[:0], np.zeros(0, int), 25, 10).shape == (0, 5)


def test_split_by_block_keeps_neighbours_of_validation_out_of_training():
    frames = [("a", i) for i in range(100)] + [("b", i) for i in range(0, 40, 2)]
    val, left_out = split_by_block(frames, 0.2, block=10, gap=3, seed=0)
    assert val == split_by_block(list(reversed(frames)), 0.2, block=10, gap=3, seed=0)[0]
    assert len({i // 10 for c, i in val if c == "a"}) == 2  # 2 of a's 10 blocks
    assert len({i // 10 for c, i in val if c == "b"}) == 1  # round(0.2 * 4) = 1 of b's 4
    train = set(frames) - val - left_out
    assert not val & left_out
    for clip in ("a", "b"):
        held = np.array([i for c, i in val if c == clip])
        for c, i in train:
            if c == clip:
                assert np.abs(held - i).min() > 3
    with pytest.raises(DatasetBuildError, match="block"):
        split_by_block(frames, 0.2, block=0)


class GridKeypoints:
    """A stand-in extractor: keypoints on a 4 px grid over the whole image."""

    class _Kps:
        def __init__(self, xy):
            self.points_xy = xy

    def detect(self, image):
        h, w = image.shape[:2]
        ys, xs = np.mgrid[2:h:4, 2:w:4]
        return self._Kps(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32))


def textured_frames(count, seed=0):
    """Left half uniform noise (dense texture), right half flat grey (no texture)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        img = np.full((64, 128), 128, np.uint8)
        img[:, :64] = rng.integers(0, 256, (64, 64), dtype=np.uint8)
        out.append((i, img))
    return out


def test_region_dataset_boxes_the_textured_half(tmp_path):
    frames = textured_frames(10)
    summary = build_dataset([("A", frames)], tmp_path / "ds", labels="regions", cell=32, n=17,
                            extractor=GridKeypoints(), block=2, gap=1)
    doc = yaml.safe_load((tmp_path / "ds" / "data.yaml").read_text())
    assert doc["labels"] == "regions" and doc["cell"] == 32 and doc["block"] == 2
    # 5 blocks of 2 frames: 1 to validation, its neighbours within 1 frame left out.
    assert summary.frames["val"] == 2 and summary.frames["train"] + summary.left_out == 8
    assert summary.left_out in (1, 2)
    text = next((tmp_path / "ds" / "labels" / "train").glob("*.txt")).read_text().split()
    box = np.array(text, dtype=float)
    # one box: the noise half's cells are class 6 (id 5), merged into one 64 x 64 rectangle
    assert np.allclose(box, [5, 0.25, 0.5, 0.5, 1.0])
    with pytest.raises(DatasetBuildError, match="labels"):
        build_dataset([("A", frames)], tmp_path / "other", labels="patches")


def test_keypoint_score_counts_and_ratios():
    dropped = np.array([True, True, False, False, True])
    target = np.array([True, False, True, False, True])
    s = KeypointScore.of(dropped, target)
    assert (s.tp, s.fp, s.fn, s.tn) == (2, 1, 1, 1)
    assert s.precision == pytest.approx(2 / 3) and s.recall == pytest.approx(2 / 3)
    total = s + KeypointScore.of(np.array([True]), np.array([True]))
    assert (total.tp, total.precision) == (3, 0.75)
    assert np.isnan(KeypointScore().precision) and np.isnan(KeypointScore().recall)


class LeftHalf:
    """A filter that drops every keypoint in the image's left half."""

    def keep(self, image, points_xy, sizes):
        return points_xy[:, 0] >= image.shape[1] / 2


def test_score_filter_against_the_direct_classes():
    score = score_filter(LeftHalf(), textured_frames(2), GridKeypoints(), n=17)
    # The left half's patches are class 6 but those near its edges, which see the flat half or
    # the padding (224 of 256 per frame, printed by keypoint_classes); the right half has none.
    assert (score.tp, score.fp, score.fn) == (2 * 224, 2 * 32, 0)
    assert score.tp + score.fp + score.fn + score.tn == 2 * 16 * 32


def test_the_shipped_model_finds_class_6_on_a_clip_it_never_saw(shared_data, capsys):
    """KITTI 06 is in no training set of the shipped model; every 10th frame, 2000 keypoints."""
    import json

    from semantic_filter.__main__ import main

    assert main(["val", "--model", str(DEFAULT_MODEL), "--clip", "KITTI/06", "--data-root",
                 str(shared_data), "--every", "10"]) == 0
    got = json.loads(capsys.readouterr().out)["results"][0]
    assert got["conf"] == 0.1 and got["classes"] == [6]  # the model's own operating point
    score = got["all"]
    assert score["tp"] + score["fp"] + score["fn"] + score["tn"] == 6 * 2000
    # measured: recall 0.784 at precision 0.770 (69 % of these keypoints are class 6)
    assert score["recall"] >= 0.65 and score["precision"] >= 0.72
