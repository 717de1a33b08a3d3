"""Bag-of-words speed: ``Vocabulary.transform`` of the ORB descriptors of one KITTI 07 frame.

Usage: python benchmarks/bench_vocabulary.py [--data-root ../shared/data] [--repeat 200]
       [--vocabulary FILE] [--frame 40] [--n 1000]

Extracts the frame's ORB with the odometry's extractor, keeps the first ``--n`` descriptors
and times ``transform`` (median of ``--repeat`` calls per clock, wall and CPU time of this
process; on a shared machine the CPU time is the steadier figure), after one untimed call that
loads the compiled kernel. Also prints the cost of one database query against keyframes of the clip.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from numba import njit

from pyvslam.config import FeatureConfig
from pyvslam.datasets import open_sequence
from pyvslam.frontend.features import OrbExtractor
from pyvslam.frontend.matching import POPCOUNT
from pyvslam.place.database import KeyframeDatabase
from pyvslam.place.vocabulary import Vocabulary, default_vocabulary


@njit(cache=True)
def descend_with_table(desc, centres, first_child, n_children, popcount):
    """The tree descent of pyvslam.place._kernels with 32 lookups in a 256-entry table."""
    leaf = np.empty(desc.shape[0], np.int32)
    for i in range(desc.shape[0]):
        node = 0
        while n_children[node] > 0:
            best, best_c = 1 << 30, -1
            for c in range(first_child[node], first_child[node] + n_children[node]):
                h = 0
                for b in range(32):
                    h += popcount[desc[i, b] ^ centres[c, b]]
                if h < best:
                    best, best_c = h, c
            node = best_c
        leaf[i] = node
    return leaf


def median_ms(fn, repeat: int) -> tuple[float, float]:
    """Median wall and CPU milliseconds of one call, over ``repeat`` calls of each clock."""
    wall = timeit.repeat(fn, number=1, repeat=repeat)
    cpu = timeit.repeat(fn, timer=time.process_time, number=1, repeat=repeat)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--vocabulary", help="vocabulary .npz (default: the shipped one)")
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--frame", type=int, default=40)
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args()

    voc = Vocabulary.load(args.vocabulary) if args.vocabulary else default_vocabulary()
    seq = open_sequence("KITTI/07", data_root=args.data_root)
    extractor = OrbExtractor(FeatureConfig())
    desc = extractor.detect_distinct(seq.frame(args.frame).image)[0].descriptors[: args.n]
    voc.transform(desc)  # loads the compiled kernel from numba's cache (or compiles it)
    wall, cpu = median_ms(lambda: voc.transform(desc), args.repeat)
    print(f"vocabulary: {voc.n_words} words, k={voc.k}, levels={voc.levels}")
    print(f"transform of {len(desc)} descriptors: {wall:.3f} ms wall, {cpu:.3f} ms CPU (median)")
    tree = (desc, voc.centres, voc.first_child, voc.n_children, POPCOUNT)
    descend_with_table(*tree)
    wall, cpu = median_ms(lambda: descend_with_table(*tree), args.repeat)
    print(f"  the descent alone with a 256-entry table: {wall:.3f} ms wall, {cpu:.3f} ms CPU")

    db = KeyframeDatabase()
    for i in range(0, len(seq), 2):
        db.add(i, voc.transform(extractor.detect_distinct(seq.frame(i).image)[0].descriptors)[0])
    bow = voc.transform(desc)[0]
    wall, cpu = median_ms(lambda: db.query(bow, 10), max(args.repeat // 10, 5))
    print(f"query against {len(db)} keyframes: {wall:.3f} ms wall, {cpu:.3f} ms CPU (median)")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
