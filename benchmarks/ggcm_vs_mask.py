"""How well GGCM-E classes find dense texture: keypoint classes against a synthetic clip's masks.

Usage: python benchmarks/ggcm_vs_mask.py SYNTH_FOLDER [SYNTH_FOLDER ...] [--every 10] [--th 0.25]

For every ``--every``-th frame of each folder written by ``pyvslam synth``, the keypoints the
odometry would hand to a filter (default config: ORB over the grid, repeated-texture twins left
out) are given their GGCM-E class (n = 33, l = 16, th = 0.25 unless --th) and looked up in the
frame's dense-texture mask, as ``synth_mask`` does. Prints, per class, how many keypoints it
holds and what share of them lies on the mask; then, for the filter "drop classes >= c", its
precision (share of the dropped keypoints that are on the mask) and recall (share of the mask's
keypoints it drops). No timing: this measures what the classes mean, not how fast they are computed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pyvslam.datasets.synth.mask_filter import SynthMaskFilter
from pyvslam.datasets.tum import TumSequence
from pyvslam.odometry import VisualOdometry
from semantic_filter import GgcmFilter
from semantic_filter.ggcm import class_count


def classes_and_mask(folder: Path, every: int, th: float) -> tuple[np.ndarray, np.ndarray]:
    """(classes, on_mask) of every keypoint of every ``every``-th frame of one synth folder."""
    seq = TumSequence(folder)
    vo = VisualOdometry(seq.camera)  # only its front end is used, frame by frame
    ggcm, oracle = GgcmFilter(th=th), SynthMaskFilter(folder)
    classes, on_mask = [], []
    for index in range(0, len(seq), every):
        frame = seq.frame(index)
        kps = vo.prepare(frame).keypoints
        oracle.on_frame(frame.index, frame.timestamp)
        classes.append(ggcm.classify(frame.image, kps.points_xy))
        on_mask.append(~oracle.keep(frame.image, kps.points_xy, kps.sizes))
    return np.concatenate(classes), np.concatenate(on_mask)


def report(name: str, classes: np.ndarray, on_mask: np.ndarray) -> None:
    top = class_count(16)
    print(f"\n{name}: {len(classes)} keypoints, {on_mask.mean():.1%} on the dense-texture mask")
    print("class  keypoints  share   on mask | drop classes >= c: precision  recall  kept")
    for c in range(top + 1):
        here = classes == c
        share = on_mask[here].mean() if here.any() else float("nan")
        line = f"{c:5d}  {here.sum():9d}  {here.mean():5.1%}  {share:7.1%}"
        if c >= 1:
            drop = classes >= c
            precision = on_mask[drop].mean() if drop.any() else float("nan")
            recall = drop[on_mask].mean() if on_mask.any() else float("nan")
            line += f" | {'':17}{precision:9.1%} {recall:7.1%} {1 - drop.mean():5.1%}"
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="folders written by pyvslam synth")
    ap.add_argument("--every", type=int, default=10, help="use every k-th frame (default 10)")
    ap.add_argument("--th", type=float, default=0.25, help="GGCM-E energy threshold (0.25)")
    args = ap.parse_args()
    pooled = ([], [])
    for folder in args.folders:
        classes, on_mask = classes_and_mask(folder, args.every, args.th)
        report(str(folder), classes, on_mask)
        pooled[0].append(classes)
        pooled[1].append(on_mask)
    if len(args.folders) > 1:
        report("all folders", np.concatenate(pooled[0]), np.concatenate(pooled[1]))


if __name__ == "__main__":
    main()
