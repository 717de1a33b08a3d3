"""``python -m pyvslam ablate``: filtered against unfiltered over many seeded runs, and a report."""

from __future__ import annotations

import argparse
import sys

from ..config import parse_key_values


def register(sub: argparse._SubParsersAction) -> None:
    from ..ablation.plan import GRAMMAR_HELP, PRESETS

    p = sub.add_parser(
        "ablate",
        help="run filters against each other over many seeds and write a report",
        description="Each (sequence, filter, run) is one VO run; run i uses seed base-seed+i for "
        "every filter, so runs pair up. Runs that finished are kept: run the same command again "
        "to resume. The report (DIR/report.md, summary.csv, paired.csv, runs.csv, PNGs) gives "
        "medians over runs, the change against 'none' and a paired Wilcoxon test.",
        epilog="presets: " + "; ".join(
            f"{name}: {cfg['sequences']} filters={cfg['filters']} runs={cfg['runs']}"
            f" max_frames={cfg['max_frames']}" for name, cfg in PRESETS.items()),
    )
    p.add_argument("--preset", choices=sorted(PRESETS),
                   help="a named plan; --seq/--filters/--runs/--max-frames override it")
    p.add_argument("--seq", action="append", default=[],
                   help="sequence (repeatable, or comma-separated), e.g. KITTI/07")
    p.add_argument("--filters", action="append", default=[], help=GRAMMAR_HELP)
    p.add_argument("--runs", type=int, help="runs per sequence and filter (default 11)")
    p.add_argument("--base-seed", type=int, default=0, help="seed of run 0 (default 0)")
    p.add_argument("--max-frames", type=int, help="stop each run after this many frames (0: the whole sequence)")
    p.add_argument("--data-root", help="dataset folder (default: $PYVSLAM_DATA, else ./data)")
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="config override given to every run, e.g. features.n_features=1500")
    p.add_argument("--out", required=True, help="ablation folder (an existing one is resumed)")
    p.add_argument("--jobs", type=int, default=1, help="runs at the same time (default 1)")
    p.add_argument("--executor", choices=("process", "serial", "ray"), default="process",
                   help="worker processes (default), this process, or Ray")
    p.add_argument("--address", help="Ray cluster address (with --executor ray; the ablation "
                   "folder must be on a file system every node sees)")
    p.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing; rewrite the report from the runs recorded in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ..ablation import ablate, plan_from_options

    plan = plan_from_options(
        preset=args.preset, sequences=args.seq, filters=args.filters, runs=args.runs,
        base_seed=args.base_seed, max_frames=args.max_frames, data_root=args.data_root,
        config=parse_key_values(args.set, "--set"),
    )
    result = ablate(plan, args.out, jobs=args.jobs, executor=args.executor,
                    address=args.address, retry_failed=args.retry_failed,
                    run_nothing=args.report_only, progress=not args.no_progress)
    print(result.summary())
    if result.n_failed:  # the report is written, but the ablation is not what was asked for
        print(f"error: {result.n_failed} of {len(result.outcomes)} runs failed; each one's "
              f"error is in its outcome.json under {result.out_dir / 'runs'}", file=sys.stderr)
        return 1
    return 0
