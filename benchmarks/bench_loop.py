"""Loop closing, relocalization and map merging: the same runs with the parts on and off.

Usage:
    # loop closing: each seed with loop.enabled true and false, medians and ratio
    python benchmarks/bench_loop.py /path/to/rendered/loop_drive --seeds 0 1 2 3 4
    python benchmarks/bench_loop.py /path/to/rendered/loop_room --config handheld
    # relocalization: frames 60-64 black against the uninterrupted run
    python benchmarks/bench_loop.py KITTI/07 --data-root ../shared/data --blackout 60-64
    # no false loop: loops reported on a sequence without revisits
    python benchmarks/bench_loop.py KITTI/06 --data-root ../shared/data --seeds 0 1 2 --only-on

A sequence is a name (``KITTI/07``), or a folder rendered by ``python -m pyvslam synth``.
Each line is one run: frames posed, ATE RMSE (Sim(3) per map segment), loops, merges,
reinitializations, how each loss ended, frames/s. The summary gives medians over seeds.
``--jobs 2`` runs two at a time (each single-threaded, as the ablation runs them); frames/s
is then not a speed figure.
"""

from __future__ import annotations

import argparse
import logging
import statistics
from concurrent.futures import ProcessPoolExecutor

SINGLE_THREAD = {"features.frontend_thread": False, "backend.helper_process": False}


def one_run(job: tuple) -> dict:
    seq, data_root, seed, loop, blackout, sets, single, preset = job
    import pyvslam
    from pyvslam.config import parse_key_values
    from pyvslam.configs import load_config_source

    config = load_config_source(preset) if preset else {}
    config.update({"loop.enabled": loop, **parse_key_values(sets, "--set")})
    if single:
        config.update(SINGLE_THREAD)
    res = pyvslam.run(
        seq, data_root=data_root, seed=seed, config=config, write=False, blackout=blackout
    )
    vo_counts = res.counts
    return {
        "seed": seed,
        "loop": loop,
        "blackout": blackout,
        "posed": len(res.trajectory),
        "frames": len(res.frames),
        "ate": res.ate.rmse if res.ate is not None else float("nan"),
        "segments": len(res.ate.segments) if res.ate is not None else 0,
        "loops": vo_counts.get("loops", 0),
        "merges": vo_counts.get("merges", 0),
        "reinit": vo_counts.get("reinitializations", 0),
        "fps": len(res.frames) / res.seconds if res.seconds else 0.0,
        "losses": getattr(res, "losses", []),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--blackout", default=None, metavar="FIRST-LAST")
    ap.add_argument("--only-on", action="store_true", help="only runs with loop closing on")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides key=value")
    ap.add_argument("--config", default=None, help="a preset name (handheld) or a YAML file")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    def job(seed: int, loop: bool, blackout: str | None) -> tuple:
        single = args.jobs > 1
        return (args.sequence, args.data_root, seed, loop, blackout, args.set, single, args.config)

    jobs = []
    for seed in args.seeds:
        if args.blackout:
            jobs += [job(seed, True, None), job(seed, True, args.blackout)]
        else:
            jobs += [job(seed, loop, None) for loop in ((True,) if args.only_on else (True, False))]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one_run, jobs))
    else:
        rows = [one_run(j) for j in jobs]
    print(f"{args.sequence}  config={args.config}  sets={args.set}  jobs={args.jobs}")
    print("seed loop blackout  posed   ATE m    seg loops merges reinit fps  losses")
    for r in rows:
        losses = ", ".join(
            f"{x['frame']}+{x['frames']}:{x['ended']}@{x['at']}" for x in r["losses"]
        )
        print(
            f"{r['seed']:4d} {r['loop']!s:5s} {r['blackout']!s:8s} {r['posed']:4d}/{r['frames']:<4d}"
            f" {r['ate']:7.4f} {r['segments']:4d} {r['loops']:5d} {r['merges']:6d} {r['reinit']:6d}"
            f" {r['fps']:5.1f}  {losses}"
        )

    def med(sel, key):
        vals = [r[key] for r in rows if sel(r)]
        return statistics.median(vals) if vals else float("nan")

    if args.blackout:
        a = med(lambda r: r["blackout"] is None, "ate")
        b = med(lambda r: r["blackout"] is not None, "ate")
        print(f"median ATE uninterrupted {a:.4f}, with blackout {b:.4f}, ratio {b / a:.3f}")
        resumed = [
            x["at"] - int(args.blackout.split("-")[1]) - 1
            for r in rows
            if r["blackout"]
            for x in r["losses"]
            if x["ended"] == "relocalized"
        ]
        reinit = sum(r["reinit"] for r in rows if r["blackout"])
        print(
            f"frames after the images return until tracked: {resumed}; reinitializations {reinit}"
        )
        return
    on = med(lambda r: r["loop"], "ate")
    print(f"median ATE loop on {on:.4f}; loops per seed {[r['loops'] for r in rows if r['loop']]}")
    if not args.only_on:
        off = med(lambda r: not r["loop"], "ate")
        print(f"median ATE loop off {off:.4f}; ratio on/off {on / off:.3f}")
        print(
            f"median fps on {med(lambda r: r['loop'], 'fps'):.2f}, "
            f"off {med(lambda r: not r['loop'], 'fps'):.2f}"
        )


if __name__ == "__main__":
    main()
