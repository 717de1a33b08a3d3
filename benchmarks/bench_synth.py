"""Rendering speed of the synthetic sequences (scene build + ray casting + PNG writing).

Usage: python benchmarks/bench_synth.py [--frames 300] [--presets drive sweep ...]
Prints one line per preset: wall and CPU seconds (CPU counts every thread), frames per second,
and the time a scene build alone takes (it is part of the total).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from pyvslam.datasets import synth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--presets", nargs="+", default=list(synth.PRESETS))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            t0 = time.perf_counter()
            synth.scene_for(preset, seed=0, frames=args.frames)
            build = time.perf_counter() - t0
            t0, c0 = time.perf_counter(), time.process_time()
            synth.render(
                Path(tmp) / preset, preset, frames=args.frames, width=args.width, height=args.height
            )
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
            print(
                f"{preset:14s} {args.frames} frames {args.width}x{args.height}: {total:6.1f} s wall, "
                f"{cpu:6.1f} s CPU ({args.frames / total:5.1f} frames/s; scene build {build:.1f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
