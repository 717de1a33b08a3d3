"""Speed of the local bundle adjustment on a synthetic window, by stage and by optimizer.

The window: 8 keyframes (2 fixed), 1500 points, about 6000 observations, 5 % gross outliers,
the initial estimate perturbed by 0.2 deg / 2 cm / 2 cm. Each figure is the median of
``--repeats`` runs, in milliseconds of this process's CPU time (gtsam's pip wheel runs
single-threaded here, so on an idle machine this is the wall-clock time; on the shared 2-core
development machine it keeps other people's jobs out of the figure).

    python benchmarks/bench_ba.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pyvslam.backend import bundle_adjustment as ba
from pyvslam.backend.synthetic import make_window


def _median_ms(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        start = time.process_time()
        out = fn()
        times.append(time.process_time() - start)
    return 1e3 * float(np.median(times)), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    w = make_window(0, n_kf=8, n_points=1500, obs_per_point=4.0, outlier_ratio=0.05)
    p = w.problem
    print(f"window: {len(p.T_world_cam)} keyframes, {len(p.points_xyz)} points, "
          f"{len(p.obs_kf)} observations, {int(w.outlier.sum())} outliers")

    total, r = _median_ms(lambda: ba.bundle_adjust(p), args.repeats)
    print(f"bundle_adjust (LM, <=10 it): {total:.1f} ms, {r.iterations} iterations")

    gate_ms, keep = _median_ms(lambda: ba._gate(p, 8.0), args.repeats)
    build_ms, (graph, values) = _median_ms(lambda: ba._build(p, keep, 2.0), args.repeats)
    print(f"  gate {gate_ms:.1f} ms, build {build_ms:.1f} ms ({graph.size()} factors)")
    opt_ms, (result, it, e0, e1) = _median_ms(lambda: ba._optimize(graph, values, 10),
                                              args.repeats)
    print(f"  optimize {opt_ms:.1f} ms ({it} it, error {e0:.0f} -> {e1:.0f})")
    back_ms, (T, X) = _median_ms(lambda: ba._read_back(p, keep, result), args.repeats)
    cls_ms, _ = _median_ms(lambda: ba._classify(p, keep, T, X, 5.991), args.repeats)
    print(f"  read back {back_ms:.1f} ms, classify {cls_ms:.1f} ms")

    print("options (optimize stage only):")
    for method, solver, iterations in [
        ("lm", "MULTIFRONTAL_CHOLESKY", 10),
        ("lm", "SEQUENTIAL_CHOLESKY", 10),
        ("lm", "SEQUENTIAL_CHOLESKY", 3),
        ("lm", "SEQUENTIAL_CHOLESKY", 1),
        ("gauss-newton", "SEQUENTIAL_CHOLESKY", 10),
        ("dogleg", "SEQUENTIAL_CHOLESKY", 10),
    ]:
        ms, (res, it, e0, e1) = _median_ms(
            lambda: ba._optimize(graph, values, iterations, method, solver), args.repeats
        )
        T, _ = ba._read_back(p, keep, res)
        err = np.linalg.norm(T[:, :3, 3] - w.T_true[:, :3, 3], axis=1).max()
        print(f"  {method:12s} {solver:22s} max_it {iterations:2d}: {ms:7.1f} ms, {it} it, "
              f"error {e1:.0f}, worst pose {100 * err:.2f} cm")


if __name__ == "__main__":
    main()
