"""How much of the camera's translation a run recovers along each of the camera's own axes.

Usage: python benchmarks/translation_axes.py RUN_DIR GROUND_TRUTH [--times TIMES] [--frames 10]

RUN_DIR is a ``pyvslam run`` results folder (its ``trajectory.tum``), GROUND_TRUTH a TUM file,
or a KITTI poses file with ``--times`` its sequence's ``times.txt``. For every posed frame and
the one ``--frames`` posed frames later, the translation between them is taken in the first
one's camera (x right, y down, z forward), for the run and for the ground truth. One factor
scales the run's steps to metres (least squares over all of them); then, per axis, the slope of
the run's component on the true one (1: recovered; 0: not seen at all) and their correlation.

Why per axis: a monocular camera cannot tell a small step sideways from a small turn unless its
map knows which points are near and which far. When the map's depths are noisy the tracking
reads part of every sideways step as a turn, and the x and y slopes fall below 1 while z (a
step forward, which no turn imitates) stays near 1. A run can align to the ground truth with a
low ATE while hardly moving sideways at all when the true motion is mostly turning.
Use it on one map's run (a run with new maps has one scale per map).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pyvslam import io as pio
from pyvslam.geometry import invert

MAX_TIME_DIFF_S = 0.02  # a run's pose and a true pose this close in time are one instant


def relative_steps(T_world_cam: np.ndarray, k: int) -> np.ndarray:
    """(N - k, 3) translation from pose i to pose i + k, in camera i."""
    return np.stack(
        [(invert(T_world_cam[i]) @ T_world_cam[i + k])[:3, 3] for i in range(len(T_world_cam) - k)]
    )


def axis_table(est: np.ndarray, true: np.ndarray) -> tuple[float, list[tuple[float, ...]]]:
    """(scale, rows): the factor taking the run's steps (M, 3) to metres, and per axis
    (true rms, run rms scaled, slope of run on true, correlation)."""
    scale = float(np.sum(est * true) / np.sum(est * est))
    rows = []
    for a in range(3):
        e, t = scale * est[:, a], true[:, a]
        slope = float(np.sum(e * t) / np.sum(t * t))
        rows.append(
            (np.sqrt(np.mean(t**2)), np.sqrt(np.mean(e**2)), slope, np.corrcoef(e, t)[0, 1])
        )
    return scale, rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a pyvslam run folder (its trajectory.tum)")
    parser.add_argument("ground_truth", type=Path, help="ground truth, TUM or KITTI format")
    parser.add_argument("--times", type=Path, help="a KITTI ground truth's times.txt")
    parser.add_argument("--frames", type=int, default=10, help="posed frames between the two")
    args = parser.parse_args(argv)
    est = pio.read_tum(args.run / "trajectory.tum")
    gt = pio.read_trajectory(args.ground_truth, args.times)
    nearest = np.clip(np.searchsorted(gt.timestamps, est.timestamps), 1, len(gt) - 1)
    before = np.abs(gt.timestamps[nearest - 1] - est.timestamps) < np.abs(
        gt.timestamps[nearest] - est.timestamps
    )
    nearest = nearest - before
    close = np.abs(gt.timestamps[nearest] - est.timestamps) <= MAX_TIME_DIFF_S
    if close.sum() <= args.frames + 2:
        raise SystemExit(f"{args.run}: {close.sum()} poses have a true pose; too few")
    steps = relative_steps(est.T_world_cam[close], args.frames)
    true = relative_steps(gt.T_world_cam[nearest[close]], args.frames)
    scale, rows = axis_table(steps, true)
    print(f"{len(steps)} steps of {args.frames} posed frames; metres per map unit {scale:.4g}")
    print("camera axis  true rms (m)  run rms (m)  slope run/true  correlation")
    for name, (t_rms, e_rms, slope, corr) in zip("xyz", rows):
        print(f"{name:<12} {t_rms:<13.4f} {e_rms:<12.4f} {slope:<15.3f} {corr:.3f}")


if __name__ == "__main__":
    main()
