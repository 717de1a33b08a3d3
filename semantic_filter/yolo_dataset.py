"""A YOLO detection dataset from GGCM-E semantic patches (the paper's training set for YOLOv8).

Each frame becomes an image; each semantic patch of that frame becomes one box, ``n x n`` pixels
centred on its inlier and clipped to the image, labelled with its class. Two groupings:

- ``eq11``: the paper's classes 1..C of Eq. 11 (C = 6 for l = 16); YOLO id = class - 1, and
  class-0 patches (no texture) are left out;
- ``raw``: the raw GGCM-E counts 1..l as l classes (Table 1's "16 classes"); count 0 left out.

Two kinds of labels: ``inliers``, the paper's (the boxes above), and ``regions``, boxes over
areas of one class made from every keypoint's own patch (:mod:`semantic_filter.yolo_regions`).

Frames are split 8:2 into train and validation *by frame*, never by patch, so no image is in
both; or, better for video, by blocks of consecutive frames with a guard gap between the two
sides (:func:`split_by_block`). Either split is seeded, so the same inputs give the same dataset.

Layout written (the one ultralytics reads)::

    OUT/data.yaml
    OUT/images/{train,val}/<sequence>_<index>.png
    OUT/labels/{train,val}/<sequence>_<index>.txt     one "class cx cy w h" row per box, in [0, 1]
"""

from __future__ import annotations

import functools
import json
import logging
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger(__name__)

GROUPINGS = ("eq11", "raw")
LABELS = ("inliers", "regions")


class DatasetBuildError(ValueError):
    """A YOLO dataset cannot be built: a bad option, or an output folder that is not empty."""


def class_count(l: int, grouping: str) -> int:
    """Number of YOLO classes: C = (l - 1) / (sqrt(l) - 1) + 1 for eq11 (6 at l = 16), l for raw."""
    if grouping not in GROUPINGS:
        raise DatasetBuildError(f"grouping {grouping!r}: expected one of {GROUPINGS}")
    side = int(round(l**0.5))
    if side * side != l or side < 2:
        raise DatasetBuildError(f"l={l}: expected a perfect square such as 9, 16 or 25")
    return (l - 1) // (side - 1) + 1 if grouping == "eq11" else l


def class_names(l: int, grouping: str) -> dict[int, str]:
    """YOLO id -> name: ``class1``.. for eq11 (the paper's numbering), ``ggcm1``.. for raw."""
    prefix = "class" if grouping == "eq11" else "ggcm"
    return {i: f"{prefix}{i + 1}" for i in range(class_count(l, grouping))}


def yolo_ids(cls: np.ndarray, ggcm: np.ndarray, grouping: str) -> np.ndarray:
    """YOLO class id per patch, -1 for patches that get no box.

    Args:
        cls: (N,) int Eq. 11 class 0..C.
        ggcm: (N,) int raw GGCM-E count 0..l.
        grouping: ``eq11`` or ``raw``.
    """
    source = np.asarray(cls if grouping == "eq11" else ggcm, dtype=np.int64)
    return np.where(source > 0, source - 1, -1)


def box_labels(
    xy: np.ndarray, ids: np.ndarray, n: int, width: int, height: int
) -> np.ndarray:
    """YOLO label rows for the patches of one frame.

    Args:
        xy: (M, 2) float inlier pixels (x right, y down).
        ids: (M,) int YOLO class ids (negative ids are skipped).
        n: patch side in pixels; the box is n x n centred on the inlier.
        width, height: image size in pixels.

    Returns:
        (K, 5) float64 rows ``class cx cy w h``, normalized to [0, 1] and clipped to the image;
        boxes that clipping leaves empty are dropped.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    ids = np.asarray(ids, dtype=np.int64)
    sel = ids >= 0
    xy, ids = xy[sel], ids[sel]
    half = n / 2.0
    x1 = np.clip(xy[:, 0] - half, 0, width)
    x2 = np.clip(xy[:, 0] + half, 0, width)
    y1 = np.clip(xy[:, 1] - half, 0, height)
    y2 = np.clip(xy[:, 1] + half, 0, height)
    ok = (x2 > x1) & (y2 > y1)
    rows = np.stack(
        [ids, (x1 + x2) / 2 / width, (y1 + y2) / 2 / height, (x2 - x1) / width, (y2 - y1) / height],
        axis=1,
    )
    return rows[ok]


def thin_boxes(rows: np.ndarray, max_boxes: int | None, rng: np.random.Generator) -> np.ndarray:
    """Drop exact duplicates (one inlier found at two pyramid levels), then keep a random subset.

    A KITTI frame has ~800 patches; a YOLO batch of such frames makes ultralytics' label
    assigner cost minutes per step on a CPU, so training sets cap the boxes per frame. A uniform
    random subset keeps the class shares (Table 2) unchanged in expectation.
    """
    rows = np.unique(rows, axis=0) if len(rows) else rows
    if max_boxes is not None and len(rows) > max_boxes:
        rows = rows[np.sort(rng.choice(len(rows), size=max_boxes, replace=False))]
    return rows


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, K) IoU of label rows ``a`` (M, 5) and ``b`` (K, 5), both ``class cx cy w h``.

    The IoU is a ratio of areas, so it is the same in normalized and in pixel coordinates.
    """
    a1, a2 = a[:, None, 1:3] - a[:, None, 3:5] / 2, a[:, None, 1:3] + a[:, None, 3:5] / 2
    b1, b2 = b[None, :, 1:3] - b[None, :, 3:5] / 2, b[None, :, 1:3] + b[None, :, 3:5] / 2
    inter = np.clip(np.minimum(a2, b2) - np.maximum(a1, b1), 0, None).prod(axis=2)
    union = a[:, None, 3] * a[:, None, 4] + b[None, :, 3] * b[None, :, 4] - inter
    return inter / np.maximum(union, 1e-12)


def non_overlapping(rows: np.ndarray, max_iou: float, rng: np.random.Generator) -> np.ndarray:
    """A greedy subset of label rows in which no two boxes overlap by more than ``max_iou``.

    ~800 same-size boxes of a KITTI frame overlap heavily and often disagree on the class: a
    detector cannot output them (its NMS keeps one of each overlapping group), so as targets they
    contradict each other. Visiting the boxes in a seeded random order and keeping each one that
    overlaps no kept box above the bound still covers the textured regions, one box per place.

    Args:
        rows: (K, 5) ``class cx cy w h``.
        max_iou: the largest IoU allowed between two kept boxes, in [0, 1).
        rng: picks the visiting order (same seed, same subset).

    Returns:
        (J, 5) the kept rows, in their original order.
    """
    if not 0 <= max_iou < 1:
        raise DatasetBuildError(f"max_iou={max_iou}: expected a number in [0, 1)")
    if len(rows) == 0:
        return rows
    iou = box_iou(rows, rows)
    free = np.ones(len(rows), dtype=bool)
    kept = []
    for i in rng.permutation(len(rows)):
        if free[i]:
            kept.append(i)
            free &= iou[i] <= max_iou  # also clears i itself (IoU 1 with itself)
    return rows[np.sort(kept)]


def square_tiles(width: int, height: int) -> list[tuple[int, int, int]]:
    """Square tiles of the image's short side that cover it, evenly spaced, overlapping a little.

    At imgsz 320 a whole 1226 x 370 KITTI frame is shrunk 3.8 times and a 33 px patch becomes
    ~9 px, at the limit of YOLOv8's stride-8 head; a 370 px tile is shrunk only 1.16 times
    (~28 px boxes). The training set and the run-time filter cut frames the same way.

    Returns:
        ``(x0, y0, side)`` per tile, pixels: 4 tiles for 1226 x 370, 2 for 640 x 480.
    """
    side, long = min(width, height), max(width, height)
    count = int(np.ceil(long / side))
    starts = np.round(np.linspace(0, long - side, count)).astype(int) if count > 1 else [0]
    if width >= height:
        return [(int(s), 0, side) for s in starts]
    return [(0, int(s), side) for s in starts]


def tile_rows(rows: np.ndarray, width: int, height: int, tile: tuple[int, int, int]) -> np.ndarray:
    """The label rows (normalized to the whole image) whose centre is in a tile, in its frame.

    Boxes are clipped to the tile; the rows come back normalized to the tile's side.
    """
    x0, y0, side = tile
    px = rows[:, 1:] * np.array([width, height, width, height], dtype=np.float64)
    inside = (px[:, 0] >= x0) & (px[:, 0] < x0 + side) & (px[:, 1] >= y0) & (px[:, 1] < y0 + side)
    px, ids = px[inside], rows[inside, 0]
    lo = np.clip(px[:, :2] - px[:, 2:] / 2 - [x0, y0], 0, side)
    hi = np.clip(px[:, :2] + px[:, 2:] / 2 - [x0, y0], 0, side)
    return np.column_stack([ids, (lo + hi) / 2 / side, (hi - lo) / side])


def split_by_frame(keys: Sequence[str], val_fraction: float = 0.2, seed: int = 0) -> set[str]:
    """The keys (one per frame) that go to validation: a seeded permutation, round(f * N) of them.

    At least one frame goes to each side when there are two or more frames.
    """
    if not 0 < val_fraction < 1:
        raise DatasetBuildError(f"val_fraction={val_fraction}: expected a number in (0, 1)")
    ordered = sorted(keys)
    n_val = int(round(val_fraction * len(ordered)))
    if len(ordered) >= 2:
        n_val = min(max(n_val, 1), len(ordered) - 1)
    order = np.random.default_rng(seed).permutation(len(ordered))
    return {ordered[i] for i in order[:n_val]}


def split_by_block(
    frames: Sequence[tuple[str, int]],
    val_fraction: float = 0.2,
    block: int = 30,
    gap: int = 5,
    seed: int = 0,
) -> tuple[set[tuple[str, int]], set[tuple[str, int]]]:
    """A split by blocks of consecutive frames, sequence by sequence, with a guard gap.

    Neighbouring frames of a video are nearly the same image: a split frame by frame puts a
    near copy of each validation frame in training. Here each sequence's frames are grouped by
    ``index // block``; in each sequence round(f * blocks) blocks (at least one when it has two
    or more) go to validation, a seeded choice; and the training frames within ``gap`` frames
    of a validation frame of the same sequence are left out of both splits.

    Args:
        frames: ``(sequence, frame index)`` pairs.

    Returns:
        ``(validation, left_out)``: sets of the given pairs; the rest is training.
    """
    if not 0 < val_fraction < 1:
        raise DatasetBuildError(f"val_fraction={val_fraction}: expected a number in (0, 1)")
    if block < 1 or gap < 0:
        raise DatasetBuildError(f"block={block}, gap={gap}: expected block >= 1 and gap >= 0")
    rng = np.random.default_rng(seed)
    val: set[tuple[str, int]] = set()
    left_out: set[tuple[str, int]] = set()
    for clip in sorted({c for c, _ in frames}):
        indices = np.array(sorted(i for c, i in frames if c == clip), dtype=np.int64)
        blocks = np.unique(indices // block)
        n_val = int(round(val_fraction * len(blocks)))
        if len(blocks) >= 2:
            n_val = min(max(n_val, 1), len(blocks) - 1)
        chosen = rng.permutation(blocks)[:n_val]
        in_val = np.isin(indices // block, chosen)
        val |= {(clip, int(i)) for i in indices[in_val]}
        held = indices[in_val]
        for i in indices[~in_val]:
            if held.size and np.abs(held - i).min() <= gap:
                left_out.add((clip, int(i)))
    return val, left_out


@dataclass
class DatasetSummary:
    """What :func:`build_dataset` wrote.

    Attributes:
        root: the dataset folder (holding ``data.yaml``).
        names: YOLO id -> class name.
        frames: {"train": count, "val": count} of images.
        boxes: {"train": (C,) counts per class, "val": ...}.
        sources: sequence names, in the order given.
        left_out: frames in neither split (the guard gap of :func:`split_by_block`).
    """

    root: Path
    names: dict[int, str]
    frames: dict[str, int] = field(default_factory=lambda: {"train": 0, "val": 0})
    boxes: dict[str, list[int]] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)
    left_out: int = 0

    def to_json(self) -> dict:
        return {
            "root": str(self.root),
            "names": self.names,
            "frames": self.frames,
            "boxes": self.boxes,
            "sources": self.sources,
            "left_out": self.left_out,
        }


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_") or "seq"


def _staged(frames: Iterable[tuple[int, np.ndarray]], store: dict) -> Iterator[tuple[int, np.ndarray]]:
    """Pass frames through to the patch collector, remembering each image's size and pixels."""
    for index, image in frames:
        store[int(index)] = image
        yield int(index), image


def _prepare_out(out: Path) -> None:
    if out.exists() and any(out.iterdir()):
        raise DatasetBuildError(f"output folder {out} is not empty; pass a new --out folder")
    for split in ("train", "val"):
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)


def write_data_yaml(root: Path, names: dict[int, str], extra: dict | None = None) -> Path:
    """Write ultralytics' ``data.yaml`` (path, train, val, names) plus our provenance keys."""
    import yaml

    doc = {"path": str(root.resolve()), "train": "images/train", "val": "images/val"}
    doc["names"] = {int(k): v for k, v in names.items()}
    doc.update(extra or {})
    path = root / "data.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _pieces(key: str, image: np.ndarray, label, tiles: bool):
    """(name, image, rows) to write for one frame: the frame itself, or its square tiles.

    ``label(window)`` gives the rows of the window ``(x0, y0, w, h)``, in its own frame.
    """
    h, w = image.shape[:2]
    if not tiles:
        yield key, image, label((0, 0, w, h))
        return
    for j, (x0, y0, side) in enumerate(square_tiles(w, h)):
        yield f"{key}_t{j}", image[y0 : y0 + side, x0 : x0 + side], label((x0, y0, side, side))


def _inlier_window(rows: np.ndarray, width: int, height: int, window) -> np.ndarray:
    """The inlier boxes of a window: all of them for the whole image, else :func:`tile_rows`."""
    x0, y0, w, h = window
    if (x0, y0, w, h) == (0, 0, width, height):
        return rows
    return tile_rows(rows, width, height, (x0, y0, w))


def _write_image(out: Path, split: str, name: str, image: np.ndarray, rows: np.ndarray) -> None:
    cv2.imwrite(str(out / "images" / split / f"{name}.png"), image)
    text = "".join(f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}\n" for r in rows)
    (out / "labels" / split / f"{name}.txt").write_text(text)


def _collect(frames, collect, **params):
    if collect is None:
        from .patches import collect_patches as collect
    return collect(frames, **params)


def _inlier_labels(frames, collect, grouping, n, max_iou, max_boxes, rng, **params):
    """``{index: (image, label)}`` of the paper's labels: a box at each semantic patch."""
    store: dict[int, np.ndarray] = {}
    ps = _collect(_staged(frames, store), collect, n=n, **params)
    ids = yolo_ids(ps.cls, ps.ggcm, grouping)
    out = {}
    for index in np.unique(ps.frame):
        image = store[int(index)]
        at = ps.frame == index
        h, w = image.shape[:2]
        labels = box_labels(ps.xy[at], ids[at], n, w, h)
        labels = np.unique(labels, axis=0) if len(labels) else labels
        if max_iou is not None:
            labels = non_overlapping(labels, max_iou, rng)
        rows = thin_boxes(labels, max_boxes, rng)
        out[int(index)] = (image, functools.partial(_inlier_window, rows, w, h))
    return out


def _region_labels(frames, grouping, every, n, l, th, n_features, cell, extractor=None):
    """``{index: (image, label)}`` of region labels (:mod:`semantic_filter.yolo_regions`)."""
    from .yolo_regions import keypoint_classes, odometry_extractor, window_rows

    extractor = extractor or odometry_extractor(n_features)
    out = {}
    for index, image in frames:
        if int(index) % every:
            continue
        xy, ggcm, cls = keypoint_classes(image, extractor, n, l, th)
        ids = yolo_ids(cls, ggcm, grouping)
        out[int(index)] = (image, functools.partial(window_rows, xy, ids, cell=cell))
    return out


def build_dataset(
    sources: Sequence[tuple[str, Iterable[tuple[int, np.ndarray]]]],
    out: str | Path,
    l: int = 16,
    th: float = 0.25,
    n: int = 33,
    every: int = 1,
    n_features: int = 2000,
    grouping: str = "eq11",
    val_fraction: float = 0.2,
    seed: int = 0,
    max_boxes: int | None = None,
    max_iou: float | None = None,
    tiles: bool = False,
    labels: str = "inliers",
    cell: int = 32,
    block: int | None = None,
    gap: int = 0,
    collect=None,
    extractor=None,
) -> DatasetSummary:
    """Write a YOLO dataset from the GGCM-E classes of some sequences.

    Args:
        sources: (name, frames) pairs; frames yields ``(index, (H, W) uint8 gray)``.
        out: a new or empty folder.
        l, th, n, every, n_features: patch and keypoint settings (``every``: every k-th frame).
        grouping: ``eq11`` (the paper's C classes) or ``raw`` (the l GGCM-E counts).
        val_fraction, seed: the split (the seed also picks the capped boxes).
        max_boxes: at most this many boxes per frame (None: all); see :func:`thin_boxes`.
        max_iou: keep only a subset of boxes overlapping each other by at most this IoU
            (None: all); see :func:`non_overlapping`. Applied before ``max_boxes``.
        tiles: write each frame as the square tiles of :func:`square_tiles` (one image and
            label file per tile, ``<key>_t<j>``), all in the frame's split.
        labels: ``inliers``, the paper's (a box at each semantic patch of
            ``semantic_filter.patches.collect_patches``), or ``regions``, boxes over areas of one
            class from every keypoint's patch (``semantic_filter.yolo_regions``, cells of
            ``cell`` pixels; the inlier options ``max_iou`` and ``max_boxes`` do not apply).
        block, gap: None splits frame by frame (:func:`split_by_frame`); a number splits each
            sequence by blocks of that many frames and leaves out of training the frames within
            ``gap`` of a validation frame (:func:`split_by_block`).
        collect: the patch collector (default ``collect_patches``), replaceable in tests.
        extractor: the keypoint detector of region labels (default: the odometry's ORB).

    Returns:
        A :class:`DatasetSummary`; it is also written as ``OUT/summary.json``.
    """
    if labels not in LABELS:
        raise DatasetBuildError(f"labels={labels!r}: expected one of {LABELS}")
    out = Path(out)
    names = class_names(l, grouping)
    _prepare_out(out)
    framed: dict[tuple[str, int], tuple[np.ndarray, object]] = {}
    summary = DatasetSummary(root=out, names=names)
    rng = np.random.default_rng(seed)
    for name, frames in sources:
        if labels == "regions":
            got = _region_labels(frames, grouping, every, n, l, th, n_features, cell, extractor)
        else:
            got = _inlier_labels(frames, collect, grouping, n, max_iou, max_boxes, rng,
                                 every=every, l=l, th=th, n_features=n_features)
        framed.update({(_slug(name), index): value for index, value in got.items()})
        summary.sources.append(name)
        log.info("%s: %d frames", name, len(got))
    if not framed:
        raise DatasetBuildError("no frame gave a label; nothing to train on")
    if block is None:
        keys = {f"{clip}_{index:06d}": (clip, index) for clip, index in framed}
        val_keys = split_by_frame(list(keys), val_fraction, seed)
        val, left_out = {keys[k] for k in val_keys}, set()
    else:
        val, left_out = split_by_block(list(framed), val_fraction, block, gap, seed)
    summary.boxes = {"train": [0] * len(names), "val": [0] * len(names)}
    summary.left_out = len(left_out)
    for (clip, index), (image, label) in framed.items():
        if (clip, index) in left_out:
            continue
        split = "val" if (clip, index) in val else "train"
        for name, tile, part in _pieces(f"{clip}_{index:06d}", image, label, tiles):
            _write_image(out, split, name, tile, part)
            summary.frames[split] += 1
            counts = np.bincount(part[:, 0].astype(np.int64), minlength=len(names))
            summary.boxes[split] = [a + int(b) for a, b in zip(summary.boxes[split], counts)]
    extra = {"nc": len(names), "l": l, "th": th, "n": n, "grouping": grouping, "seed": seed,
             "labels": labels, "tiles": "short_side" if tiles else "none"}
    if labels == "regions":
        extra.update(cell=cell, n_features=n_features)
    else:
        extra.update(max_boxes=max_boxes, max_iou=max_iou)
    if block is not None:
        extra.update(block=block, gap=gap)
    write_data_yaml(out, names, extra)
    (out / "summary.json").write_text(json.dumps(summary.to_json(), indent=2))
    return summary


def export_dataset(
    seqs: Sequence[str],
    out: str | Path,
    data_root: str | Path | None = None,
    synth: Sequence[str | Path] = (),
    **options,
) -> DatasetSummary:
    """:func:`build_dataset` over named pyvslam sequences and synthetic sequence folders.

    Args:
        seqs: sequence names as ``pyvslam.datasets.open_sequence`` takes them (``KITTI/07``).
        out: a new or empty folder.
        data_root: where the datasets live (``--data-root``).
        synth: folders written by ``python -m pyvslam synth --out DIR``.
        **options: the keyword arguments of :func:`build_dataset`.
    """
    from pyvslam.datasets import open_sequence  # the public loader API, not pyvslam's internals

    opened = [open_sequence(s, data_root=data_root) for s in seqs]
    opened += [open_sequence(str(d)) for d in synth]
    names = list(seqs) + [f"synth_{Path(d).name}" for d in synth]
    from .patches import progress_bar

    def frames_of(name: str, seq) -> Iterable[tuple[int, np.ndarray]]:  # its bar when it starts
        for f in progress_bar(seq, f"dataset {name}"):
            yield f.index, f.image

    sources = [(nm, frames_of(nm, sq)) for nm, sq in zip(names, opened)]
    return build_dataset(sources, out, **options)
