"""A YOLO detection dataset from GGCM-E semantic patches (the paper's training set for YOLOv8).

Each frame becomes an image; each semantic patch of that frame becomes one box, ``n x n`` pixels
centred on its inlier and clipped to the image, labelled with its class. Two groupings:

- ``eq11``: the paper's classes 1..C of Eq. 11 (C = 6 for l = 16); YOLO id = class - 1, and
  class-0 patches (no texture) are left out;
- ``raw``: the raw GGCM-E counts 1..l as l classes (Table 1's "16 classes"); count 0 left out.

Frames are split 8:2 into train and validation *by frame*, never by patch, so no image is in
both; the split is a seeded permutation, so the same inputs give the same dataset.

Layout written (the one ultralytics reads)::

    OUT/data.yaml
    OUT/images/{train,val}/<sequence>_<index>.png
    OUT/labels/{train,val}/<sequence>_<index>.txt     one "class cx cy w h" row per box, in [0, 1]
"""

from __future__ import annotations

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


class DatasetBuildError(ValueError):
    """A YOLO dataset cannot be built: a bad option, or an output folder that is not empty."""


def class_count(l: int, grouping: str) -> int:  # noqa: E741 (the paper's name)
    """Number of YOLO classes: C = (l - 1) / (sqrt(l) - 1) + 1 for eq11 (6 at l = 16), l for raw."""
    if grouping not in GROUPINGS:
        raise DatasetBuildError(f"grouping {grouping!r}: expected one of {GROUPINGS}")
    side = int(round(l**0.5))
    if side * side != l or side < 2:
        raise DatasetBuildError(f"l={l}: expected a perfect square such as 9, 16 or 25")
    return (l - 1) // (side - 1) + 1 if grouping == "eq11" else l


def class_names(l: int, grouping: str) -> dict[int, str]:  # noqa: E741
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


@dataclass
class DatasetSummary:
    """What :func:`build_dataset` wrote.

    Attributes:
        root: the dataset folder (holding ``data.yaml``).
        names: YOLO id -> class name.
        frames: {"train": count, "val": count} of images.
        boxes: {"train": (C,) counts per class, "val": ...}.
        sources: sequence names, in the order given.
    """

    root: Path
    names: dict[int, str]
    frames: dict[str, int] = field(default_factory=lambda: {"train": 0, "val": 0})
    boxes: dict[str, list[int]] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "root": str(self.root),
            "names": self.names,
            "frames": self.frames,
            "boxes": self.boxes,
            "sources": self.sources,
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


def _collect(frames, collect, **params):
    if collect is None:
        from .patches import collect_patches as collect
    return collect(frames, **params)


def build_dataset(
    sources: Sequence[tuple[str, Iterable[tuple[int, np.ndarray]]]],
    out: str | Path,
    l: int = 16,  # noqa: E741
    th: float = 0.25,
    n: int = 33,
    every: int = 1,
    n_features: int = 2000,
    grouping: str = "eq11",
    val_fraction: float = 0.2,
    seed: int = 0,
    max_boxes: int | None = None,
    collect=None,
) -> DatasetSummary:
    """Write a YOLO dataset from the semantic patches of some sequences.

    Args:
        sources: (name, frames) pairs; frames yields ``(index, (H, W) uint8 gray)``.
        out: a new or empty folder.
        l, th, n, every, n_features: passed to ``semantic_filter.patches.collect_patches``.
        grouping: ``eq11`` (the paper's C classes) or ``raw`` (the l GGCM-E counts).
        val_fraction, seed: the by-frame split (the seed also picks the capped boxes).
        max_boxes: at most this many boxes per frame (None: all); see :func:`thin_boxes`.
        collect: the patch collector (default ``collect_patches``), replaceable in tests.

    Returns:
        A :class:`DatasetSummary`; it is also written as ``OUT/summary.json``.
    """
    out = Path(out)
    names = class_names(l, grouping)
    _prepare_out(out)
    rows: dict[str, np.ndarray] = {}
    images: dict[str, np.ndarray] = {}
    summary = DatasetSummary(root=out, names=names)
    rng = np.random.default_rng(seed)
    for name, frames in sources:
        store: dict[int, np.ndarray] = {}
        ps = _collect(
            _staged(frames, store), collect, every=every, n=n, l=l, th=th, n_features=n_features
        )
        ids = yolo_ids(ps.cls, ps.ggcm, grouping)
        for index in np.unique(ps.frame):
            image = store[int(index)]
            at = ps.frame == index
            key = f"{_slug(name)}_{int(index):06d}"
            labels = box_labels(ps.xy[at], ids[at], n, image.shape[1], image.shape[0])
            rows[key] = thin_boxes(labels, max_boxes, rng)
            images[key] = image
        summary.sources.append(name)
        log.info("%s: %d frames, %d patches", name, len(np.unique(ps.frame)), len(ps.frame))
    if not rows:
        raise DatasetBuildError("no frame gave a semantic patch; nothing to train on")
    val = split_by_frame(list(rows), val_fraction, seed)
    summary.boxes = {"train": [0] * len(names), "val": [0] * len(names)}
    for key, label in rows.items():
        split = "val" if key in val else "train"
        cv2.imwrite(str(out / "images" / split / f"{key}.png"), images[key])
        text = "".join(f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}\n" for r in label)
        (out / "labels" / split / f"{key}.txt").write_text(text)
        summary.frames[split] += 1
        counts = np.bincount(label[:, 0].astype(np.int64), minlength=len(names))
        summary.boxes[split] = [a + int(b) for a, b in zip(summary.boxes[split], counts)]
    extra = {"nc": len(names), "l": l, "th": th, "n": n, "grouping": grouping, "seed": seed,
             "max_boxes": max_boxes}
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
    sources = [(nm, ((f.index, f.image) for f in sq)) for nm, sq in zip(names, opened)]
    return build_dataset(sources, out, **options)
