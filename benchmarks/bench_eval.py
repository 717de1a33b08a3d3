"""Speed of trajectory I/O and evaluation: TUM write/read and evaluate() on KITTI-sized inputs.

Usage: python benchmarks/bench_eval.py [--poses 4541] [--repeats 5]
(4541 poses = KITTI 00, the longest sequence the paper evaluates.) Prints the median wall time
of each step over the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from pyvslam import io as pio
from pyvslam.evaluation import evaluate
from pyvslam.types import Trajectory


def synthetic(n: int, seed: int = 0) -> tuple[Trajectory, Trajectory]:
    """A winding ground truth and a scaled, rotated, noisy estimate of it (10 Hz)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 6 * np.pi, n)
    gt_pos = np.stack([100 * np.cos(s), np.sin(3 * s), 80 * np.sin(s)], axis=1)
    quats = Rotation.from_euler("y", s[:, None]).as_quat()
    gt = Trajectory(np.arange(n) * 0.1, pio.poses_from_tq(gt_pos, quats))
    R = Rotation.from_euler("xyz", [5, 30, -10], degrees=True).as_matrix()
    est_pos = 0.4 * gt_pos @ R.T + [3, 1, -2] + rng.normal(scale=0.5, size=(n, 3))
    est = Trajectory(gt.timestamps + 0.003, pio.poses_from_tq(est_pos, quats))
    return est, gt


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=4541)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    est, gt = synthetic(args.poses)
    evaluate(est, gt)  # warm-up: imports evo
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "est.txt"
        t_write = median_time(lambda: pio.write_tum(path, est), args.repeats)
        t_read = median_time(lambda: pio.read_tum(path), args.repeats)
    t_eval = median_time(lambda: evaluate(est, gt), args.repeats)
    print(f"{args.poses} poses, median of {args.repeats}:")
    print(f"  write_tum  {t_write * 1e3:8.1f} ms")
    print(f"  read_tum   {t_read * 1e3:8.1f} ms")
    print(f"  evaluate   {t_eval * 1e3:8.1f} ms  (associate + Sim(3) + APE + RPE)")


if __name__ == "__main__":
    main()
