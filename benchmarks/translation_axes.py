"""How much of the camera's translation a run recovers along each of the camera's own axes.

Usage: python benchmarks/translation_axes.py RUN_DIR GROUND_TRUTH [--times TIMES] [--frames 10]

RUN_DIR is a ``pyvslam run`` results folder (its ``trajectory.tum``), GROUND_TRUTH a TUM file,
or a KITTI poses file with ``--times`` its sequence's ``times.txt``. The steps between posed
frames ``--frames`` apart, in the first one's camera, against the true ones, per axis
(:mod:`pyvslam.evaluation.axes` says how and why): a slope near 1 is a recovered translation;
x and y slopes well below 1 while z stays near 1 are sideways steps the tracking read as turns.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pyvslam import io as pio
from pyvslam.evaluation.axes import translation_axes


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a pyvslam run folder (its trajectory.tum)")
    parser.add_argument("ground_truth", type=Path, help="ground truth, TUM or KITTI format")
    parser.add_argument("--times", type=Path, help="a KITTI ground truth's times.txt")
    parser.add_argument("--frames", type=int, default=10, help="posed frames between the two")
    args = parser.parse_args(argv)
    est = pio.read_tum(args.run / "trajectory.tum")
    gt = pio.read_trajectory(args.ground_truth, args.times)
    res = translation_axes(est, gt, args.frames)
    print(f"{res.steps} steps of {args.frames} posed frames; metres per map unit "
          f"{res.metres_per_unit:.4g}")  # fmt: skip
    print("camera axis  true rms (m)  run rms (m)  slope run/true  correlation")
    for a, name in enumerate("xyz"):
        print(
            f"{name:<12} {res.true_rms[a]:<13.4f} {res.run_rms[a]:<12.4f} "
            f"{res.slope[a]:<15.3f} {res.correlation[a]:.3f}"
        )


if __name__ == "__main__":
    main()
