"""GGCM-E speed: reference loop, numpy batch, compiled kernel, and 2000 keypoints of a KITTI frame.

Usage: python benchmarks/bench_ggcm.py [--data-root ../shared/data] [--repeat 20] [--cold]

Prints patches/s and ms per 2000 keypoints (best of --repeat, wall clock and CPU time of this
process; on a shared machine the CPU time is the steadier figure). The first-call time is
measured in a fresh interpreter: with numba's on-disk cache present it is the cache load,
with --cold the cache files of semantic_filter/_kernels.py are deleted first (a full compile).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from semantic_filter import extract_patches, ggcm_e, ggcm_e_at

FIRST_CALL = (
    "import time, numpy as np; t = time.perf_counter(); import semantic_filter as sf; "
    "sf.ggcm_e_at(np.zeros((64, 64), np.uint8), np.array([[5.0, 5.0]])); "
    "print(time.perf_counter() - t)"
)


def best(fn, repeat: int) -> tuple[float, float]:
    """Best wall and CPU seconds of ``repeat`` calls."""
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return min(walls), min(cpus)


def first_call_seconds(cold: bool) -> float:
    if cold:
        for f in (REPO / "semantic_filter" / "__pycache__").glob("_kernels.*.nb[ic]"):
            f.unlink()
    out = subprocess.run(
        [sys.executable, "-c", FIRST_CALL], capture_output=True, text=True, check=True, cwd=REPO
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--cold", action="store_true", help="delete the numba cache first")
    args = ap.parse_args()
    print(
        f"first call (import + kernel {'compile' if args.cold else 'cache load'}): "
        f"{first_call_seconds(args.cold):.2f} s"
    )
    img = cv2.imread(
        str(Path(args.data_root) / "KITTI/sequences/07/image_0/000000.png"), cv2.IMREAD_GRAYSCALE
    )
    pts = np.float32([k.pt for k in cv2.ORB_create(2000).detect(img, None)])
    patches = extract_patches(img, pts)
    n = len(pts)
    print(f"KITTI 07 frame 0: {img.shape[1]}x{img.shape[0]}, {n} ORB keypoints, n=33 l=16 th=0.25")
    rows = [
        (
            "reference per-patch loop (200 patches)",
            lambda: ggcm_e(patches[:200], method="reference"),
            200,
            1,
        ),
        ("numpy batch", lambda: ggcm_e(patches, method="numpy"), n, 3),
        ("fast kernel on extracted patches", lambda: ggcm_e(patches), n, args.repeat),
        ("extract_patches alone", lambda: extract_patches(img, pts), n, args.repeat),
        (
            "ggcm_e_at: frame + keypoints (padding included)",
            lambda: ggcm_e_at(img, pts),
            n,
            args.repeat,
        ),
    ]
    print(f"{'what':50s} {'patches/s (cpu)':>16s} {'ms/2000 wall':>13s} {'ms/2000 cpu':>12s}")
    for name, fn, count, repeat in rows:
        wall, cpu = best(fn, repeat)
        print(
            f"{name:50s} {count / cpu:16,.0f} {wall / count * 2000e3:13.2f} {cpu / count * 2000e3:12.2f}"
        )


if __name__ == "__main__":
    main()
