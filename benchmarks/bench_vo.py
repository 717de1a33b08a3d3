"""Run the odometry over a sequence: ATE (Sim(3)), frames posed, per-stage ms, frames/s, memory.

Usage:
    python benchmarks/bench_vo.py KITTI/07 [--data-root ../shared/data] [--frames N] [--no-ba]
    python benchmarks/bench_vo.py --synth drive --frames 1000 --rss
    python benchmarks/bench_vo.py path/to/rendered/synth/folder
    python benchmarks/bench_vo.py KITTI/07 --config realtime
    python benchmarks/bench_vo.py KITTI/07 --set features.frontend_thread=false   # one thread
    python benchmarks/bench_vo.py KITTI/07 --set backend.deferred_s=0   # wait for each BA

CPU time per frame (time.process_time, all threads of this process: OpenCV may use two; plus
the bundle-adjustment helper process's) is printed next to wall-clock frames/s, since on a shared machine the wall clock also measures the
other jobs.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from pyvslam.config import VOConfig, override
from pyvslam.configs import load_config_source
from pyvslam.errors import DatasetError
from pyvslam.odometry import STAGES, VisualOdometry, prepared_frames
from pyvslam.types import TrackState


def rss_mib(pid: int | str = "self") -> float:
    """Current resident memory of a process (this one by default) in MiB (Linux /proc)."""
    with open(f"/proc/{pid}/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def open_any(args):
    from pyvslam.datasets import open_sequence

    if args.synth:
        from pyvslam.datasets.synth import render
        from pyvslam.datasets.tum import TumSequence

        out = Path(tempfile.mkdtemp(prefix="bench_vo_")) / args.synth
        render(out, preset=args.synth, frames=args.frames or 300, seed=0)
        return TumSequence(out)
    if Path(args.sequence).is_dir():  # an already rendered synth folder (TUM layout)
        from pyvslam.datasets.tum import TumSequence

        return TumSequence(Path(args.sequence))
    return open_sequence(args.sequence, data_root=args.data_root)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("sequence", nargs="?", default="KITTI/07")
    ap.add_argument(
        "--data-root", default=str(Path(__file__).resolve().parents[2] / "shared" / "data")
    )
    ap.add_argument("--synth", default=None, help="a synth preset instead of a sequence")
    ap.add_argument("--frames", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-ba", action="store_true")
    ap.add_argument("--rss", action="store_true", help="print resident memory every 100 frames")
    ap.add_argument("--config", default=None, help="a preset name (realtime) or a YAML file")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides key=value")
    ap.add_argument("-v", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.DEBUG if args.v else logging.WARNING)
    seq = open_any(args)
    changes = load_config_source(args.config) if args.config else {}
    changes.update(dict(kv.split("=", 1) for kv in args.set))
    if args.no_ba:
        changes["backend.enabled"] = "false"
    cfg = override(VOConfig(), changes)
    vo = VisualOdometry(seq.camera, cfg, seed=args.seed)
    n = min(len(seq), args.frames) if args.frames else len(seq)
    results, t_read = [], 0.0
    if vo.mapper.helper is not None:
        # It starts in the background (~0.3 s); a run's windows before that stay in-process.
        vo.mapper.helper.wait_ready()
        helper_cpu_start, helper_windows_start = (
            vo.mapper.helper.cpu_seconds,
            vo.mapper.helper.windows,
        )
    t_start, cpu_start = time.perf_counter(), time.process_time()
    # As `pyvslam run`: frames are read, detected and filtered in worker threads ahead of the
    # tracking (features.frontend_thread, on by default; --set features.frontend_thread=false
    # for one thread). "read" is the decoding time, spent in whichever thread decodes.
    frames = prepared_frames(vo, seq.frame, range(n), threaded=cfg.features.frontend_thread)
    with contextlib.closing(frames):
        for i, prepared in frames:
            if isinstance(prepared, DatasetError):  # an unreadable frame stops a benchmark
                raise prepared
            t_read += prepared.read_ms / 1000
            results.append(vo.process(prepared))
            if args.rss and (i + 1) % 100 == 0:
                proc = getattr(vo.mapper.helper, "_proc", None)
                helper = f", BA helper process {rss_mib(proc.pid):.1f} MiB" if proc else ""
                print(
                    f"frame {i + 1}: rss {rss_mib():.1f} MiB{helper}, "
                    f"map points {results[-1].n_map_points}"
                )
    vo.finish()  # the last deferred window (backend.deferred_s)
    wall, cpu = time.perf_counter() - t_start, time.process_time() - cpu_start
    helper = vo.mapper.helper  # bundle adjustment in the helper process: its CPU time counts too
    if helper is not None:
        ba_cpu, windows = (
            helper.cpu_seconds - helper_cpu_start,
            helper.windows - helper_windows_start,
        )
        cpu += ba_cpu
        print(
            f"bundle adjustment in the helper process: {windows} windows, "
            f"{1000 * ba_cpu / max(windows, 1):.1f} ms CPU each "
            f"(written into the map up to {vo.config.backend.deferred_s} s later)"
        )
    report(seq, vo, results, wall, t_read, n)
    print(f"cpu {1000 * cpu / n:.1f} ms per frame, load average {os.getloadavg()[0]:.2f}")


def report(seq, vo, results, wall, t_read, n) -> None:
    traj = vo.trajectory()
    init = next((r.index for r in results if r.state != TrackState.NOT_INITIALIZED), None)
    print(
        f"frames {n}, posed {len(traj)} ({100 * len(traj) / n:.1f}%), init frame {init}, "
        f"keyframes {len(vo.keyframe_trajectory())}, breaks {len(vo.breaks)}"
    )
    print("states", {k: v for k, v in vo.counts.items() if v})
    ms = {s: np.mean([r.timings_ms[s] for r in results]) for s in STAGES}
    print(
        "mean ms per frame: "
        + ", ".join(f"{s} {v:.1f}" for s, v in ms.items())
        + f", read {1000 * t_read / n:.1f}"
    )
    print(f"wall {wall:.2f} s, {n / wall:.1f} frames/s (including image reading)")
    if seq.ground_truth is not None and len(traj) > 2:
        from pyvslam.evaluation import evaluate

        ate = evaluate(traj, seq.ground_truth, align="sim3")
        print(f"ATE RMSE (Sim3) {ate.rmse:.3f} m, path {seq.ground_truth.path_length():.1f} m")


if __name__ == "__main__":
    main()
