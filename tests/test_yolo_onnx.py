"""The YOLO filter at run time: the shipped ONNX model under onnxruntime (base install only)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semantic_filter.yolo_onnx import DEFAULT_MODEL, ModelLoadError, YoloFilter, load_model

FIXTURE = Path(__file__).parent / "fixtures" / "yolo" / "ultralytics_boxes.json"
# The threshold the fixture was recorded at (the filter's default 0.25).
CONF = json.loads(FIXTURE.read_text())["conf"]
# Torch and onnxruntime scores differ by ~1e-5; a box within this of the threshold may still fall
# either side (and, through NMS, let a neighbour through), so only surer boxes must match.
MARGIN = 0.02


@pytest.fixture(scope="module")
def kitti(shared_data):
    from pyvslam.datasets import open_sequence

    return open_sequence("KITTI/07", data_root=shared_data)


def test_shipped_model_describes_itself():
    _, info = load_model(DEFAULT_MODEL)
    assert info.imgsz == 192 and info.batched  # a frame's tiles go through as one batch
    assert info.names == {i: f"class{i + 1}" for i in range(6)}
    assert info.meta["nc"] == "6" and info.meta["l"] == "16" and info.meta["th"] == "0.25"
    assert info.tiles == "short_side" and info.meta["labels"] == "regions"
    assert info.meta["cell"] == "32" and info.meta["conf"] == "0.1"
    assert YoloFilter().detector.conf == 0.1  # the card's operating point is the default
    assert DEFAULT_MODEL.stat().st_size < 15 * 2**20


def crop(image: np.ndarray, tile) -> np.ndarray:
    """The network input of one fixture record: a tile ``(x0, y0, side)`` of the frame, or all."""
    if tile is None:
        return image
    x0, y0, side = tile
    return image[y0 : y0 + side, x0 : x0 + side]


def match(ref_xyxy, ref_cls, ours_xyxy, ours_cls):
    """For each reference box, the largest coordinate difference (px) to our nearest same-class box."""
    worst = []
    for box, c in zip(ref_xyxy, ref_cls):
        same = ours_xyxy[ours_cls == c]
        worst.append(np.abs(same - box).max(axis=1).min() if len(same) else np.inf)
    return np.asarray(worst)


def test_onnxruntime_agrees_with_recorded_ultralytics_boxes(shared_data):
    from pyvslam.datasets import open_sequence

    doc = json.loads(FIXTURE.read_text())
    flt = YoloFilter(conf=doc["conf"], iou=doc["iou"])
    compared = 0
    for rec in doc["frames"]:
        frame = open_sequence(rec["seq"], data_root=shared_data).frame(rec["frame"]).image
        det = flt.detector(crop(frame, rec.get("tile")))
        ref_xyxy, ref_conf = np.array(rec["xyxy"]).reshape(-1, 4), np.array(rec["conf"])
        ref_cls = np.array(rec["cls"], dtype=np.int64)
        sure = ref_conf >= doc["conf"] + MARGIN
        assert (match(ref_xyxy[sure], ref_cls[sure], det.xyxy, det.cls) <= 1.0).all(), rec["seq"]
        ours = det.conf >= doc["conf"] + MARGIN
        assert (match(det.xyxy[ours], det.cls[ours], ref_xyxy, ref_cls) <= 1.0).all(), rec["seq"]
        compared += int(sure.sum())
    assert compared >= 10  # the fixture is not trivially empty


def test_keep_drops_exactly_the_points_inside_dropped_boxes(kitti):
    image = kitti.frame(10).image
    flt = YoloFilter(classes="5,6", conf=CONF)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0, 1226, 3000), rng.uniform(0, 370, 3000)]).astype(np.float32)
    sizes = np.full(3000, 31.0, np.float32)
    before_img, before_pts = image.copy(), pts.copy()
    kept = flt.keep(image, pts, sizes)
    assert kept.dtype == np.bool_ and kept.shape == (3000,)
    assert np.array_equal(image, before_img) and np.array_equal(pts, before_pts)
    boxes = flt.detector.detect_frame(image)
    inside = np.zeros(3000, bool)
    for (x1, y1, x2, y2), c in zip(boxes.xyxy, boxes.cls):
        if c in (4, 5):  # YOLO ids of paper classes 5 and 6
            inside |= (
                (pts[:, 0] >= np.floor(x1)) & (pts[:, 0] < np.ceil(x2))
                & (pts[:, 1] >= np.floor(y1)) & (pts[:, 1] < np.ceil(y2))
            )
    assert np.array_equal(kept, ~inside)
    stats = flt.stats()
    assert stats["dropped"] == int((~kept).sum()) > 0
    assert stats["boxes"] == len(boxes) and sum(stats["class_counts"].values()) == len(boxes)
    mask = flt.detection_mask(image)
    xi, yi = pts[:, 0].astype(int), pts[:, 1].astype(int)
    assert np.array_equal(kept, mask[yi, xi] > 0)


def test_score_counts_the_drops_against_the_direct_classes(kitti):
    from semantic_filter import GgcmFilter

    image = kitti.frame(10).image
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 1225, 2000), rng.uniform(0, 369, 2000)]).astype(np.float32)
    sizes = np.full(2000, 31.0, np.float32)
    plain, scored = YoloFilter(conf=CONF), YoloFilter.from_args({"conf": str(CONF), "score": "1"})
    kept = scored.keep(image, pts, sizes)
    assert np.array_equal(kept, plain.keep(image, pts, sizes))  # scoring changes no drop
    assert "keypoints" not in plain.stats()
    got = scored.stats()["keypoints"]
    target = ~GgcmFilter(classes=[6]).keep(image, pts, sizes)
    assert got == {"tp": int((~kept & target).sum()), "fp": int((~kept & ~target).sum()),
                   "fn": int((kept & target).sum()), "tn": int((kept & ~target).sum())}
    assert got["tp"] + got["fp"] == scored.stats()["dropped"] > 0
    with pytest.raises(ValueError, match="score"):
        YoloFilter.from_args({"score": "yes"})


def test_every_k_reuses_the_mask(kitti):
    flt = YoloFilter(every=3)
    calls = []
    real = flt.detector.detect_frame
    flt.detector.detect_frame = lambda img: calls.append(1) or real(img)  # count detections
    pts = np.array([[600.0, 200.0]], np.float32)
    for i in range(7):
        image = kitti.frame(i).image
        flt.keep(image, pts, np.ones(1, np.float32))
        flt.detection_mask(image)  # the same frame again: no new run
    assert len(calls) == 3  # frames 0, 3, 6


def test_a_frame_is_detected_tile_by_tile(kitti):
    from semantic_filter.yolo_dataset import square_tiles

    flt = YoloFilter()
    assert flt.detector.info.tiles == "short_side"
    image = kitti.frame(20).image
    whole = flt.detector.detect_frame(image)
    tiles = square_tiles(1226, 370)
    parts = [flt.detector(crop(image, t)) for t in tiles]
    assert len(whole) == sum(len(p) for p in parts) > 0
    at = 0
    for (x0, y0, side), part in zip(tiles, parts):
        got = whole.xyxy[at : at + len(part)]
        # shifted into frame pixels; one batch of all tiles sums in another order than one tile
        # alone, so the boxes agree to a thousandth of a pixel
        assert np.allclose(got - [x0, y0, x0, y0], part.xyxy, atol=1e-3)
        assert (got[:, [0, 2]] >= x0).all() and (got[:, [0, 2]] <= x0 + side).all()
        assert np.array_equal(whole.cls[at : at + len(part)], part.cls)
        at += len(part)


def test_a_whole_frame_as_one_strip_drops_nearly_what_the_tiles_drop(kitti, monkeypatch):
    import dataclasses

    from semantic_filter import yolo_onnx

    assert yolo_onnx.strip_size(370, 1226, 192) == (192, 640)
    assert yolo_onnx.strip_size(640, 480, 192) == (256, 192)  # portrait: the height grows
    tiles, whole = YoloFilter(), YoloFilter.from_args({"whole": "1"})
    rng = np.random.default_rng(0)
    agree = []
    for i in (0, 48, 96, 144):
        image = kitti.frame(i).image
        pts = np.column_stack([rng.uniform(0, 1225, 2000), rng.uniform(0, 369, 2000)])
        pts, sizes = pts.astype(np.float32), np.ones(2000, np.float32)
        agree.append((tiles.keep(image, pts, sizes) == whole.keep(image, pts, sizes)).mean())
    # measured 0.902-0.950 over every 16th frame: the same scale, other context at tile seams
    assert min(agree) >= 0.85
    det = whole.detector.detect_strip(kitti.frame(0).image)
    assert len(det) > 0 and det.xyxy[:, 2].max() <= 1226 and det.xyxy[:, 3].max() <= 370
    # a model whose input is fixed cannot take a strip
    fixed = dataclasses.replace(whole.detector.info, dynamic_size=False)
    monkeypatch.setattr(yolo_onnx, "load_model", lambda path, threads: (None, fixed))
    with pytest.raises(ModelLoadError, match="whole=1 needs dynamic image axes"):
        yolo_onnx.Detector(DEFAULT_MODEL, whole=True)


def test_an_unknown_tiling_is_refused(kitti):
    import dataclasses

    flt = YoloFilter()
    meta = {**flt.detector.info.meta, "tiles": "grid3x3"}
    flt.detector.info = dataclasses.replace(flt.detector.info, meta=meta)
    with pytest.raises(ModelLoadError, match="tiles='grid3x3'"):
        flt.detector.detect_frame(kitti.frame(0).image)


def test_from_args_and_errors(tmp_path):
    flt = YoloFilter.from_args({"conf": "0.4", "threads": "1", "classes": "6", "imgsz": "192"})
    assert flt.detector.conf == 0.4 and flt.drop_ids == (5,)
    with pytest.raises(ValueError, match="unknown yolo filter argument"):
        YoloFilter.from_args({"modle": "x.onnx"})
    with pytest.raises(ModelLoadError, match="nope.onnx not found"):
        YoloFilter(model=tmp_path / "nope.onnx")
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"\x08\x07not a protobuf" * 100)
    with pytest.raises(ModelLoadError, match="corrupt.onnx: not a loadable ONNX model"):
        YoloFilter(model=bad)
    with pytest.raises(ModelLoadError, match="expected 5"):
        YoloFilter(nc=5)
    with pytest.raises(ModelLoadError, match="expected imgsz=640"):
        YoloFilter(imgsz=640)
    with pytest.raises(ValueError, match="classes='7'"):
        YoloFilter(classes="7")


def test_make_filter_builds_it_by_name():
    from pyvslam.errors import FilterError
    from pyvslam.filters import make_filter

    flt = make_filter("yolo", {"every": "2"})
    assert flt.name == "yolo" and flt.every == 2
    with pytest.raises(FilterError, match="not found"):
        make_filter("yolo", {"model": "/nonexistent/m.onnx"})
