"""How a monocular map's scale changes along a run: a Sim(3) fitted to each window of poses.

Usage: python benchmarks/local_scale.py RUN_DIR GROUND_TRUTH [--times TIMES] [--window 30]

RUN_DIR is a ``pyvslam run`` results folder (its ``trajectory.tum``), GROUND_TRUTH a TUM file,
or a KITTI poses file with ``--times`` its sequence's ``times.txt``.
Each window of ``--window`` consecutive posed frames is aligned to the ground truth on its own
(Umeyama with scale, as ``evaluate`` aligns a whole run), and its scale is printed: the ground
truth's metres per unit of the map. A map that keeps its scale gives about the same figure in
every window; one whose camera stops moving while the true one goes on gives figures that grow
by orders of magnitude (that camera then scores about the spread of the true positions, however
the map is aligned).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pyvslam import io as pio
from pyvslam.errors import EvaluationError
from pyvslam.evaluation import evaluate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a pyvslam run folder (its trajectory.tum)")
    parser.add_argument("ground_truth", type=Path, help="ground truth, TUM or KITTI format")
    parser.add_argument("--times", type=Path, help="a KITTI ground truth's times.txt")
    parser.add_argument("--window", type=int, default=30, help="posed frames per window")
    args = parser.parse_args(argv)
    est = pio.read_tum(args.run / "trajectory.tum")
    gt = pio.read_trajectory(args.ground_truth, args.times)
    t0 = est.timestamps[0]
    print("first pose  time (s)  scale      rmse in the window (m)  map units moved")
    for i in range(0, len(est) - args.window + 1, args.window):
        part = est.subset(slice(i, i + args.window))
        try:
            res = evaluate(part, gt, "sim3")
            scale, rmse = f"{res.scale:<10.3g}", f"{res.rmse:.4f}"
        except EvaluationError:  # a window whose camera stands still cannot be aligned
            scale, rmse = f"{'-':<10}", "-"
        moved = part.path_length()
        print(f"{i:<11} {part.timestamps[0] - t0:<9.2f} {scale} {rmse:<23} {moved:.3g}")


if __name__ == "__main__":
    main()
