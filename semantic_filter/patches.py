"""Semantic patches (section 3.1 of the paper): textured patches around matched, consistent keypoints.

For pairs of frames K apart: ORB keypoints (2000 per frame), brute-force Hamming matching with
cross-check, the RANSAC fundamental-matrix inliers (1 px, confidence 0.99), and an n x n patch
centred on each inlier in the *first* frame of the pair, with its GGCM-E count and class. These
are the patches the paper labels to train YOLOv8 (its Table 2 gives the share of each class).
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .ggcm import (
    GgcmError,
    as_gray,
    check_params,
    class_count,
    extract_patches,
    ggcm_classes,
    ggcm_e_at,
)

log = logging.getLogger(__name__)

INDEX_COLUMNS = ("frame", "x", "y", "ggcm", "class")
RANSAC_SEED = 0  # OpenCV's RANSAC draws from its global RNG; seeding it makes a run repeatable


@dataclass(frozen=True)
class PatchSet:
    """Semantic patches and where they came from; every array has the same length N.

    Attributes:
        frame: (N,) int64 index of the frame the patch was cut from.
        xy: (N, 2) float32 pixel centre (the inlier keypoint, x right, y down) in that frame.
        ggcm: (N,) int64 GGCM-E count 0..l.
        cls: (N,) int64 class 0..C (0 = no texture).
        patches: (N, n, n) uint8 gray.
        n, l, th: the patch side, the grid size and the energy threshold used.
    """

    frame: np.ndarray
    xy: np.ndarray
    ggcm: np.ndarray
    cls: np.ndarray
    patches: np.ndarray
    n: int
    l: int
    th: float

    def __post_init__(self) -> None:
        count = len(self.frame)
        shapes = {
            "xy": (self.xy.shape, (count, 2)),
            "ggcm": (self.ggcm.shape, (count,)),
            "cls": (self.cls.shape, (count,)),
            "patches": (self.patches.shape, (count, self.n, self.n)),
        }
        for name, (got, want) in shapes.items():
            if tuple(got) != want:
                raise GgcmError(f"PatchSet.{name} has shape {tuple(got)}, expected {want}")

    def __len__(self) -> int:
        return len(self.frame)

    def class_ratios(self) -> dict[int, float]:
        """Share of each class 1..C among the textured patches (class 0 is left out entirely).

        Class-0 patches are excluded from the denominator, as in the paper's Table 2, so the
        ratios sum to 1 whenever any patch is textured (all 0.0 when none is).
        """
        classes = range(1, class_count(self.l) + 1)
        textured = int(np.count_nonzero(self.cls > 0))
        if textured == 0:
            return {c: 0.0 for c in classes}
        return {c: int(np.count_nonzero(self.cls == c)) / textured for c in classes}

    def save(self, folder: str | Path) -> None:
        """Write patches.npy ((N, n, n) uint8), index.csv (frame, x, y, ggcm, class), meta.json."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        np.save(folder / "patches.npy", self.patches)
        with open(folder / "index.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(INDEX_COLUMNS)
            for f, (x, y), g, c in zip(self.frame, self.xy, self.ggcm, self.cls):
                writer.writerow([int(f), repr(float(x)), repr(float(y)), int(g), int(c)])
        meta = {"n": self.n, "l": self.l, "th": self.th, "count": len(self)}
        (folder / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")

    @staticmethod
    def load(folder: str | Path) -> PatchSet:
        """Read a folder written by :meth:`save`; a missing file or bad row is a GgcmError."""
        folder = Path(folder)
        for name in ("patches.npy", "index.csv", "meta.json"):
            if not (folder / name).is_file():
                raise GgcmError(f"{folder / name} not found; write it with PatchSet.save")
        meta = json.loads((folder / "meta.json").read_text())
        rows = _read_index(folder / "index.csv")
        return PatchSet(
            frame=np.array([r[0] for r in rows], dtype=np.int64),
            xy=np.array([r[1:3] for r in rows], dtype=np.float32).reshape(-1, 2),
            ggcm=np.array([r[3] for r in rows], dtype=np.int64),
            cls=np.array([r[4] for r in rows], dtype=np.int64),
            patches=np.load(folder / "patches.npy"),
            n=int(meta["n"]),
            l=int(meta["l"]),
            th=float(meta["th"]),
        )


def _read_index(path: Path) -> list[tuple[int, float, float, int, int]]:
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or tuple(header) != INDEX_COLUMNS:
            raise GgcmError(f"{path}:1: expected header {','.join(INDEX_COLUMNS)}, got {header}")
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                f, x, y, g, c = row
                rows.append((int(f), float(x), float(y), int(g), int(c)))
            except ValueError:
                raise GgcmError(
                    f"{path}:{line}: expected frame,x,y,ggcm,class, got {row}"
                ) from None
        return rows


def inlier_points(first: np.ndarray, second: np.ndarray, n_features: int = 2000) -> np.ndarray:
    """Keypoints of ``first`` that match ``second`` consistently with a fundamental matrix.

    ORB (``n_features``), BFMatcher Hamming with cross-check, then cv2.findFundamentalMat with
    FM_RANSAC, 1 px, confidence 0.99 (OpenCV's RNG seeded with RANSAC_SEED first).

    Args:
        first, second: (H, W) uint8 gray images.

    Returns:
        (M, 2) float32 pixel positions in ``first``; empty when fewer than 8 matches survive.
    """
    orb = cv2.ORB_create(n_features)
    kp1, des1 = orb.detectAndCompute(first, None)
    kp2, des2 = orb.detectAndCompute(second, None)
    if des1 is None or des2 is None:
        return np.zeros((0, 2), dtype=np.float32)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(des1, des2)
    if len(matches) < 8:
        return np.zeros((0, 2), dtype=np.float32)
    pts1 = np.float32([kp1[m.queryIdx].pt for m in matches])
    pts2 = np.float32([kp2[m.trainIdx].pt for m in matches])
    cv2.setRNGSeed(RANSAC_SEED)
    _, mask = cv2.findFundamentalMat(pts1, pts2, cv2.FM_RANSAC, 1.0, 0.99)
    if mask is None:
        return np.zeros((0, 2), dtype=np.float32)
    return pts1[mask.ravel().astype(bool)]


def progress_bar(frames, desc: str):
    """``frames`` (a sequence with a length) with a progress bar; when stderr is not a terminal
    (a log file) the bar is redrawn once a second, not once a frame."""
    import sys

    from tqdm import tqdm

    return tqdm(
        frames,
        total=len(frames),
        desc=desc,
        unit="frame",
        dynamic_ncols=True,
        mininterval=0.1 if sys.stderr.isatty() else 1.0,
    )


def collect_patches(
    frames: Iterable[tuple[int, np.ndarray]],
    every: int = 1,
    n: int = 33,
    l: int = 16,
    th: float = 0.25,
    n_features: int = 2000,
) -> PatchSet:
    """The semantic patches of a stream of frames.

    Every ``every``-th frame of the stream is kept and consecutive kept frames form a pair
    (frames 0 & K, K & 2K, ...); each pair contributes one patch per RANSAC inlier, cut from its
    first frame. A pair with fewer than 8 matches contributes nothing (logged, not an error).

    Args:
        frames: (index, image) pairs, image (H, W) uint8 gray or BGR.
        every: K, the gap between the two frames of a pair (>= 1).
        n, l, th: patch side (pixels), grid size and energy threshold of GGCM-E.
        n_features: ORB keypoints per frame.

    Returns:
        a :class:`PatchSet` (empty if the stream has fewer than two kept frames).
    """
    check_params(n, l, th)
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise GgcmError(f"every must be a positive integer, got {every!r}")
    parts: dict[str, list[np.ndarray]] = {"frame": [], "xy": [], "ggcm": [], "patches": []}
    previous: tuple[int, np.ndarray] | None = None
    for position, (index, image) in enumerate(frames):
        if position % every:
            continue
        gray = as_gray(image, f"frame {index}")
        if previous is not None:
            pts = inlier_points(previous[1], gray, n_features)
            if len(pts) == 0:
                log.warning("frames %d-%d: too few matches, no patches", previous[0], index)
            parts["frame"].append(np.full(len(pts), previous[0], dtype=np.int64))
            parts["xy"].append(pts)
            parts["ggcm"].append(ggcm_e_at(previous[1], pts, n, l, th))
            parts["patches"].append(extract_patches(previous[1], pts, n))
        previous = (int(index), gray)
    return _assemble(parts, n, l, th)


def _assemble(parts: dict[str, list[np.ndarray]], n: int, l: int, th: float) -> PatchSet:
    if not parts["frame"]:
        return PatchSet(
            frame=np.zeros(0, np.int64),
            xy=np.zeros((0, 2), np.float32),
            ggcm=np.zeros(0, np.int64),
            cls=np.zeros(0, np.int64),
            patches=np.zeros((0, n, n), np.uint8),
            n=n,
            l=l,
            th=th,
        )
    ggcm = np.concatenate(parts["ggcm"])
    return PatchSet(
        frame=np.concatenate(parts["frame"]),
        xy=np.concatenate(parts["xy"]).astype(np.float32),
        ggcm=ggcm,
        cls=ggcm_classes(ggcm, l),
        patches=np.concatenate(parts["patches"]),
        n=int(n),
        l=int(l),
        th=float(th),
    )


def format_ratio_table(ratios: dict[int, float], paper: dict[int, float] | None = None) -> str:
    """A Markdown table of class ratios in percent, with the paper's beside them when given."""
    head = "| class | " + " | ".join(str(c) for c in ratios) + " |"
    rule = "|---" * (len(ratios) + 1) + "|"
    rows = ["| ours (%) | " + " | ".join(f"{100 * r:.1f}" for r in ratios.values()) + " |"]
    if paper:
        rows.append(
            "| paper (%) | " + " | ".join(f"{paper.get(c, 0.0):.1f}" for c in ratios) + " |"
        )
    return "\n".join([head, rule, *rows])


PAPER_TABLE2 = {1: 1.4, 2: 8.9, 3: 7.3, 4: 16.4, 5: 36.9, 6: 28.8}  # percent, l = 16, th = 0.25
