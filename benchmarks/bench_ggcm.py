"""GGCM-E speed: reference loop, numpy batch, compiled kernel, and 2000 keypoints of a KITTI frame.

Usage: python benchmarks/bench_ggcm.py [--data-root ../shared/data] [--repeat 20] [--cold]
       [--against GIT_REV]

Prints patches/s and ms per 2000 keypoints (median of --repeat, wall clock and CPU time of this
process; on a shared machine the CPU time is the steadier figure) and the load average. The
first-call time is measured in a fresh interpreter: with numba's on-disk cache present it is the
cache load, with --cold the cache files of semantic_filter/_kernels.py are deleted first (a full
compile). --against REV also times the kernel module of that git revision on the same keypoints,
alternating calls with the working tree's, and prints the ratio: the fair comparison on a loaded machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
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


def median_times(fn, repeat: int) -> tuple[float, float]:
    """Median wall and CPU seconds of ``repeat`` calls."""
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return float(np.median(walls)), float(np.median(cpus))


def kernels_at(rev: str, folder: Path):
    """The semantic_filter/_kernels.py of git revision ``rev``, imported as its own module."""
    src = subprocess.run(
        ["git", "show", f"{rev}:semantic_filter/_kernels.py"],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    ).stdout
    path = folder / "kernels_at_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("kernels_at_rev", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def compare_with(rev: str, img: np.ndarray, pts: np.ndarray, repeat: int) -> None:
    """Median CPU ms of the working tree's kernel and of ``rev``'s on the same padded frame, alternating."""
    from semantic_filter import _kernels
    from semantic_filter.ggcm import _intensity_table, _padded_and_corners, split_bounds

    padded, corners = _padded_and_corners(img, pts, 33)
    starts, sizes = split_bounds(33, 4)
    args = (padded, corners, starts, sizes, 16, 0.25, _intensity_table(16))
    with tempfile.TemporaryDirectory() as folder:
        old = kernels_at(rev, Path(folder))
        if not np.array_equal(old.counts_at_corners(*args), _kernels.counts_at_corners(*args)):
            raise SystemExit(f"counts differ from revision {rev}")
        times: dict[str, list[float]] = {"today": [], rev: []}
        for _ in range(repeat):
            for name, fn in (("today", _kernels.counts_at_corners), (rev, old.counts_at_corners)):
                c = time.process_time()
                fn(*args)
                times[name].append(time.process_time() - c)
    ms = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
    print(
        f"kernel alone, median CPU ms per {len(pts)} keypoints: today {ms['today']:.2f}, "
        f"{rev} {ms[rev]:.2f} (x{ms[rev] / ms['today']:.2f}); identical counts"
    )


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
    ap.add_argument("--against", metavar="GIT_REV", help="also time this revision's kernel")
    args = ap.parse_args()
    print("load average at start: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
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
        wall, cpu = median_times(fn, repeat)
        print(
            f"{name:50s} {count / cpu:16,.0f} {wall / count * 2000e3:13.2f} {cpu / count * 2000e3:12.2f}"
        )

    if args.against:
        compare_with(args.against, img, pts, args.repeat)
    print("load average at end: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
