"""Memory over a long run: resident memory and the map's own arrays against keyframes.

Usage:
    python -m pyvslam synth --preset loop_drive --frames 3000 --out /tmp/loop_drive_3000
    python benchmarks/bench_memory.py /tmp/loop_drive_3000 [--every 50] [--set key=value ...]

The odometry runs frame by frame in this process (place recognition and loop closing on, as by
default). Each time the run has made ``--every`` more keyframes, one line: frame, keyframes
(every map), living map points (those of the local maps; forgotten ones live on in the
landmarks), the process's resident memory (VmRSS) and the bytes held by the atlas (its maps,
keyframes, landmarks and the place database: every numpy array reachable from it, counted once,
a pending global bundle adjustment's problem included). The summary fits both against keyframes by least squares and gives MiB per 1000
keyframes, over the whole run and over its first and second half (growth at most linear: a
second-half slope no larger than the first's), and the run's ATE where it has ground truth.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def vm_rss_mib() -> float:
    """The process's resident memory, MiB (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def array_bytes(obj, seen: set[int] | None = None, depth: int = 0) -> int:
    """Bytes of every numpy array reachable from ``obj`` (attributes, dataclass fields, lists,
    tuples, dicts, sets), each counted once."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 12:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj.base if isinstance(obj.base, np.ndarray) else None
        return 0 if base is not None and id(base) in seen else obj.nbytes
    if isinstance(obj, (str, bytes, int, float, bool, type(None))):
        return 0
    if isinstance(obj, dict):
        items = list(obj.values())
    elif isinstance(obj, (list, tuple, set, frozenset)):
        items = list(obj)
    elif dataclasses.is_dataclass(obj):
        items = [getattr(obj, f.name, None) for f in dataclasses.fields(obj)]
    elif hasattr(obj, "__dict__"):
        items = list(vars(obj).values())
    elif hasattr(obj, "__slots__"):
        items = [getattr(obj, s, None) for s in obj.__slots__]
    else:
        return 0
    return sum(array_bytes(x, seen, depth + 1) for x in items)


def slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y against x (NaN with fewer than 2 distinct x)."""
    if len(np.unique(x)) < 2:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("sequence", help="a sequence name or a rendered synth folder")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--every", type=int, default=50, help="a line every this many keyframes")
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    import cv2

    from pyvslam.api import resolve_config
    from pyvslam.config import parse_key_values
    from pyvslam.datasets import open_sequence
    from pyvslam.odometry import VisualOdometry

    seq = open_sequence(args.sequence, data_root=args.data_root)
    config = resolve_config(parse_key_values(args.set, "--set"))
    cv2.setRNGSeed(args.seed)
    vo = VisualOdometry(seq.camera, config, seed=args.seed)
    n = len(seq) if args.max_frames is None else min(len(seq), args.max_frames)
    rows, next_at, start = [], args.every, time.perf_counter()
    print(f"{seq.name}: {n} frames, a line every {args.every} keyframes")
    print("frame  keyframes  points  rss_MiB  atlas_MiB  loops  maps")
    for i in range(n):
        vo.process(seq.frame(i))
        maps = vo.atlas.maps
        kfs = sum(len(m.keyframes) for m in maps)
        if kfs >= next_at or i == n - 1:
            next_at = kfs + args.every
            points = sum(int(m.alive.sum()) for m in maps)
            row = (i, kfs, points, vm_rss_mib(), array_bytes(vo.atlas) / 2**20)
            rows.append(row)
            print(
                f"{i:5d}  {kfs:9d}  {points:6d}  {row[3]:7.1f}  {row[4]:9.1f}  "
                f"{len(vo.atlas.loops):5d}  {len(maps):4d}",
                flush=True,
            )
    vo.finish()
    seconds = time.perf_counter() - start
    a = np.array(rows, np.float64)
    half = len(a) // 2
    print(
        f"{n} frames in {seconds:.0f} s ({n / seconds:.1f} frames/s), {len(vo.atlas.loops)} loops"
    )
    if seq.ground_truth is not None and len(vo.atlas.maps) == 1:  # one map: one Sim(3)
        from pyvslam.evaluation import evaluate

        ate = evaluate(vo.trajectory(), seq.ground_truth, align="sim3")
        print(f"ATE RMSE (Sim(3)) {ate.rmse:.4f} m over {len(vo.trajectory())} posed frames")
    for name, col in (("resident memory", 3), ("atlas arrays", 4)):
        whole = slope(a[:, 1], a[:, col]) * 1000
        first = slope(a[: half + 1, 1], a[: half + 1, col]) * 1000
        second = slope(a[half:, 1], a[half:, col]) * 1000
        print(
            f"{name}: {whole:.1f} MiB per 1000 keyframes (first half {first:.1f}, "
            f"second half {second:.1f}); {a[-1, col]:.1f} MiB at {int(a[-1, 1])} keyframes"
        )


if __name__ == "__main__":
    main()
