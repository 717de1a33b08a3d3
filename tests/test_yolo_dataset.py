"""The YOLO training set: boxes from patches, the by-frame split, and a real-clip export."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from semantic_filter.yolo_dataset import (
    DatasetBuildError,
    box_labels,
    build_dataset,
    class_count,
    class_names,
    split_by_frame,
    yolo_ids,
)


def test_class_counts_follow_eq11_and_table1():
    # Table 1: l=9 -> 5 classes, l=16 -> 6, l=25 -> 7 (eq11); raw uses the l counts.
    assert [class_count(l, "eq11") for l in (9, 16, 25)] == [5, 6, 7]
    assert [class_count(l, "raw") for l in (9, 16, 25)] == [9, 16, 25]
    assert class_names(16, "eq11")[5] == "class6"
    with pytest.raises(DatasetBuildError, match="perfect square"):
        class_count(12, "eq11")
    with pytest.raises(DatasetBuildError, match="grouping"):
        class_count(16, "paper")


def test_yolo_ids_drop_class_zero_and_shift_by_one():
    cls = np.array([0, 1, 6, 3])
    ggcm = np.array([0, 2, 16, 7])
    assert yolo_ids(cls, ggcm, "eq11").tolist() == [-1, 0, 5, 2]
    assert yolo_ids(cls, ggcm, "raw").tolist() == [-1, 1, 15, 6]


def test_box_labels_are_clipped_to_the_image():
    xy = np.array([[50.0, 40.0], [2.0, 3.0], [99.0, 79.0], [10.0, 10.0]])
    ids = np.array([0, 4, 5, -1])
    rows = box_labels(xy, ids, n=10, width=100, height=80)
    assert rows.shape == (3, 5)
    np.testing.assert_allclose(rows[0], [0, 0.5, 0.5, 0.1, 10 / 80])
    # (2, 3) with n=10 covers x in [0, 7], y in [0, 8] after clipping
    np.testing.assert_allclose(rows[1], [4, 3.5 / 100, 4 / 80, 7 / 100, 8 / 80])
    x1 = rows[:, 1] - rows[:, 3] / 2
    x2 = rows[:, 1] + rows[:, 3] / 2
    assert (x1 >= -1e-12).all() and (x2 <= 1 + 1e-12).all()


def test_split_is_by_frame_deterministic_and_80_20():
    keys = [f"seq_{i:06d}" for i in range(50)]
    val = split_by_frame(keys, 0.2, seed=3)
    assert len(val) == 10
    assert val == split_by_frame(list(reversed(keys)), 0.2, seed=3)  # order of input is irrelevant
    assert val != split_by_frame(keys, 0.2, seed=4)
    assert split_by_frame(["a", "b"], 0.2, seed=0) in ({"a"}, {"b"})  # both sides non-empty


class FakePatches:
    """A PatchSet-like stand-in: three patches per frame at fixed places, classes 0, 2 and 6."""

    def __init__(self, frames):
        idx = [i for i, _ in frames]
        self.frame = np.repeat(np.array(idx, dtype=np.int64), 3)
        self.xy = np.tile(np.array([[5.0, 5.0], [40.0, 30.0], [60.0, 45.0]], np.float32), (len(idx), 1))
        self.cls = np.tile(np.array([0, 2, 6]), len(idx))
        self.ggcm = np.tile(np.array([0, 5, 16]), len(idx))


def fake_collect(frames, **params):
    return FakePatches(list(frames))


def read_split(root: Path, split: str) -> dict[str, np.ndarray]:
    out = {}
    for p in sorted((root / "labels" / split).glob("*.txt")):
        text = p.read_text().strip()
        out[p.stem] = np.array([list(map(float, r.split())) for r in text.splitlines()]).reshape(-1, 5)
    return out


def test_build_dataset_writes_yolo_layout(tmp_path):
    rng = np.random.default_rng(0)
    frames = [(i, rng.integers(0, 255, (48, 64), dtype=np.uint8)) for i in range(10)]
    summary = build_dataset([("A/x", frames), ("B", frames[:5])], tmp_path / "ds", n=10,
                            collect=fake_collect)
    assert summary.frames == {"train": 12, "val": 3}
    train, val = read_split(tmp_path / "ds", "train"), read_split(tmp_path / "ds", "val")
    assert not set(train) & set(val)
    for split in ("train", "val"):
        images = {p.stem for p in (tmp_path / "ds" / "images" / split).glob("*.png")}
        assert images == set(read_split(tmp_path / "ds", split))
    rows = np.concatenate(list(train.values()) + list(val.values()))
    assert sorted(set(rows[:, 0].astype(int))) == [1, 5]  # class 0 left out, ids = class - 1
    assert len(rows) == 2 * 15
    assert summary.boxes["train"][1] == 12 and summary.boxes["val"][5] == 3
    doc = yaml.safe_load((tmp_path / "ds" / "data.yaml").read_text())
    assert doc["train"] == "images/train" and doc["val"] == "images/val"
    assert doc["names"] == {i: f"class{i + 1}" for i in range(6)} and doc["nc"] == 6
    with pytest.raises(DatasetBuildError, match="not empty"):
        build_dataset([("A", frames)], tmp_path / "ds", collect=fake_collect)


@pytest.mark.slow
def test_export_from_a_real_clip(shared_data, tmp_path):
    """KITTI 06 frames 0-9 through the real patch collector: every box inside, ids in range."""
    from pyvslam.datasets import open_sequence
    from semantic_filter.yolo_dataset import build_dataset

    seq = open_sequence("KITTI/06", data_root=shared_data)
    frames = ((i, seq.frame(i).image) for i in range(10))
    summary = build_dataset([("KITTI/06", frames)], tmp_path / "ds", n_features=1000)
    labels = {**read_split(tmp_path / "ds", "train"), **read_split(tmp_path / "ds", "val")}
    assert summary.frames == {"train": 7, "val": 2}  # 9 pairs (the last frame has no successor)
    rows = np.concatenate(list(labels.values()))
    assert len(rows) > 100
    assert rows[:, 0].min() >= 0 and rows[:, 0].max() <= 5
    assert (rows[:, 1] - rows[:, 3] / 2 >= -1e-6).all() and (rows[:, 1] + rows[:, 3] / 2 <= 1 + 1e-6).all()
    assert (rows[:, 2] - rows[:, 4] / 2 >= -1e-6).all() and (rows[:, 2] + rows[:, 4] / 2 <= 1 + 1e-6).all()
    # An interior 33 px box on a 1226 x 370 image
    assert np.isclose(rows[:, 3].max(), 33 / 1226, atol=1e-6)


def test_thin_boxes_drops_duplicates_and_caps_deterministically():
    from semantic_filter.yolo_dataset import thin_boxes

    rows = np.array([[1, 0.5, 0.5, 0.1, 0.1]] * 3 + [[2, 0.2, 0.2, 0.1, 0.1]])
    assert len(thin_boxes(rows, None, np.random.default_rng(0))) == 2
    many = np.column_stack([np.arange(50) % 6, np.linspace(0.1, 0.9, 50), np.full((50, 3), 0.1)])
    a = thin_boxes(many, 20, np.random.default_rng(5))
    b = thin_boxes(many, 20, np.random.default_rng(5))
    assert len(a) == 20 and np.array_equal(a, b)
    assert len(np.unique(a, axis=0)) == 20  # a subset, no repeats


def test_non_overlapping_keeps_no_pair_above_the_bound():
    from semantic_filter.yolo_dataset import box_iou, non_overlapping

    rng = np.random.default_rng(3)
    centres = rng.uniform(0.05, 0.95, (400, 2))
    rows = np.column_stack([rng.integers(0, 6, 400), centres, np.full((400, 2), 0.05)])
    kept = non_overlapping(rows, 0.15, np.random.default_rng(0))
    iou = box_iou(kept, kept)
    np.fill_diagonal(iou, 0)
    assert iou.max() <= 0.15
    # Maximal: every dropped box overlaps some kept box above the bound.
    dropped = rows[~(rows[:, None, :] == kept[None]).all(axis=2).any(axis=1)]
    assert len(dropped) + len(kept) == 400 and (box_iou(dropped, kept).max(axis=1) > 0.15).all()
    again = non_overlapping(rows, 0.15, np.random.default_rng(0))
    assert np.array_equal(kept, again)
    with pytest.raises(DatasetBuildError, match="max_iou"):
        non_overlapping(rows, 1.0, np.random.default_rng(0))


def test_box_iou_of_known_boxes():
    from semantic_filter.yolo_dataset import box_iou

    a = np.array([[0, 0.5, 0.5, 0.2, 0.2]])
    b = np.array([[1, 0.6, 0.5, 0.2, 0.2], [2, 0.9, 0.9, 0.1, 0.1]])
    # Shifted by half a side: intersection 0.1 x 0.2, union 2 * 0.04 - 0.02.
    assert np.allclose(box_iou(a, b), [[0.02 / 0.06, 0.0]])


def test_square_tiles_cover_kitti_and_tum_frames():
    from semantic_filter.yolo_dataset import square_tiles

    assert square_tiles(1226, 370) == [(0, 0, 370), (285, 0, 370), (571, 0, 370), (856, 0, 370)]
    assert square_tiles(640, 480) == [(0, 0, 480), (160, 0, 480)]
    assert square_tiles(300, 500) == [(0, 0, 300), (0, 200, 300)]
    assert square_tiles(64, 64) == [(0, 0, 64)]


def test_tile_rows_move_boxes_into_the_tile():
    from semantic_filter.yolo_dataset import tile_rows

    w, h = 1226, 370
    px = np.array([[3, 300.0, 100.0, 33, 33], [4, 370.0, 20.0, 33, 33], [5, 1000.0, 200.0, 33, 33]])
    rows = px / [1, w, h, w, h]
    got = tile_rows(rows, w, h, (285, 0, 370))
    assert got[:, 0].tolist() == [3, 4]  # the box centred at x = 1000 lies in another tile
    # Box 3 (x 283.5..316.5) is clipped at the tile's left edge x = 285.
    assert np.allclose(got[0, 1:] * 370, [(0 + 31.5) / 2, 100, 31.5, 33])
    assert np.allclose(got[1, 1:] * 370, [85, 20, 33, 33])


def test_build_dataset_tiles_and_max_iou(tmp_path):
    rng = np.random.default_rng(0)
    frames = [(i, rng.integers(0, 255, (48, 100), dtype=np.uint8)) for i in range(6)]
    summary = build_dataset([("A", frames)], tmp_path / "ds", n=10, collect=fake_collect,
                            tiles=True, max_iou=0.1)
    assert summary.frames == {"train": 3 * 5, "val": 3 * 1}  # 3 tiles of 48 x 48 per frame
    for p in (tmp_path / "ds" / "images" / "train").glob("*.png"):
        assert cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).shape == (48, 48)
    labels = {**read_split(tmp_path / "ds", "train"), **read_split(tmp_path / "ds", "val")}
    # Tiles start at x = 0, 26, 52; the fake boxes are centred at x = 40 (id 1) and 60 (id 5).
    assert labels["A_000000_t0"][:, 0].tolist() == [1]
    assert labels["A_000000_t1"][:, 0].tolist() == [1, 5]
    assert labels["A_000000_t2"][:, 0].tolist() == [5]
    assert np.allclose(labels["A_000000_t1"][0, 1:] * 48, [40 - 26, 30, 10, 10], atol=1e-4)
    doc = yaml.safe_load((tmp_path / "ds" / "data.yaml").read_text())
    assert doc["tiles"] == "short_side" and doc["max_iou"] == 0.1


def test_train_cli_overrides_are_yaml_scalars():
    from semantic_filter.yolo_cli import _overrides
    from semantic_filter.yolo_train import TrainingError

    got = _overrides(["time=1.4", "cache=ram", "close_mosaic=5", "hsv_s=0.0", "rect=false"])
    assert got == {"time": 1.4, "cache": "ram", "close_mosaic": 5, "hsv_s": 0.0, "rect": False}
    with pytest.raises(TrainingError, match="expected KEY=VALUE"):
        _overrides(["mosaic"])
