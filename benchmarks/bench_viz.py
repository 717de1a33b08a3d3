"""The viewer's cost: wall time of a run with ``--rrd`` against the same run without it.

Usage:
    python benchmarks/bench_viz.py [--seq KITTI/07] [--data-root ../shared/data] [--rounds 3]

Each round runs ``pyvslam.run`` (results written, as ``python -m pyvslam run`` does) once
without a recording and once with ``rrd=...``, alternating which goes first, in one process
after a warm-up run (numba caches, the BA helper), so both see the same machine. It prints each
pair's wall times, their ratio, and the median ratio; the goal is at most 1.15. The recording
also holds every frame's JPEG image, so its size is printed too.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from pathlib import Path

import pyvslam


def timed_run(seq: str | None, data_root: str | None, out: Path, rrd: Path | None) -> float:
    t0 = time.perf_counter()
    pyvslam.run(seq, data_root=data_root, out=out, overwrite=True, rrd=rrd)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seq", default="KITTI/07", help="sequence name (default KITTI/07)")
    parser.add_argument("--data-root", default="../shared/data")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        timed_run(args.seq, args.data_root, base / "warm", base / "warm.rrd")
        ratios = []
        for k in range(args.rounds):
            order = (False, True) if k % 2 == 0 else (True, False)
            times = {}
            for record in order:
                rrd = base / f"run{k}.rrd" if record else None
                times[record] = timed_run(args.seq, args.data_root, base / f"r{k}{record}", rrd)
            ratios.append(times[True] / times[False])
            size = (base / f"run{k}.rrd").stat().st_size / 2**20
            print(
                f"round {k + 1}: without {times[False]:.2f} s, with --rrd {times[True]:.2f} s "
                f"(x{ratios[-1]:.3f}), recording {size:.1f} MiB"
            )
        print(
            f"median ratio x{statistics.median(ratios):.3f} over {args.rounds} rounds "
            f"({args.seq}; goal <= 1.15)"
        )


if __name__ == "__main__":
    main()
