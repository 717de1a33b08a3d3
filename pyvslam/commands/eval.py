"""``python -m pyvslam eval``: ATE/RPE of an estimated trajectory file against ground truth."""

from __future__ import annotations

import argparse

# Spelled out rather than imported from pyvslam.evaluation, so that building the command-line
# parser does not import scipy and numpy-heavy modules; test_evaluation checks they agree.
ALIGNMENTS = ("sim3", "se3", "none")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``eval`` subcommand."""
    parser = subparsers.add_parser(
        "eval",
        help="ATE/RPE of an estimate against ground truth (TUM or KITTI files), via evo",
        description="Associate, align (Sim(3) by default, for monocular) and report ATE "
        "RMSE/mean/median/std/max/min and RPE over 1 frame. Files with 8 columns are TUM, "
        "12 columns KITTI.",
    )
    parser.add_argument("--est", required=True, help="estimated trajectory file")
    parser.add_argument("--gt", required=True, help="ground-truth trajectory file")
    parser.add_argument(
        "--align",
        choices=ALIGNMENTS,
        default="sim3",
        help="Umeyama alignment of the estimate (default: sim3)",
    )
    parser.add_argument(
        "--max-diff",
        type=float,
        default=0.01,
        help="largest timestamp difference for association, s (default 0.01)",
    )
    parser.add_argument("--est-times", help="times.txt for a KITTI-format estimate")
    parser.add_argument("--gt-times", help="times.txt for KITTI-format ground truth")
    parser.add_argument(
        "--plot", metavar="DIR", help="write trajectory.png and ate_over_time.png into DIR"
    )
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON to FILE")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..evaluation import evaluate_files
    from ..io import write_json

    result = evaluate_files(
        args.est,
        args.gt,
        align=args.align,
        max_diff=args.max_diff,
        est_times=args.est_times,
        gt_times=args.gt_times,
    )
    print(result.summary())
    if args.json:
        write_json(args.json, result.as_dict())
    if args.plot:
        from ..evaluation.plots import save_plots

        save_plots(result, args.plot, title=_sequence_title(args.gt))  # logs each path written
    return 0


def _sequence_title(gt: str) -> str:
    """The sequence a ground-truth file belongs to, for plot titles (not its path):
    ``.../TUM/<seq>/groundtruth.txt`` -> ``<seq>``, ``.../KITTI/poses/07.txt`` -> ``KITTI 07``."""
    from pathlib import Path

    path = Path(gt)
    if path.parent.name == "poses":
        return f"{path.parent.parent.name or 'KITTI'} {path.stem}".strip()
    return path.parent.name if path.stem == "groundtruth" and path.parent.name else path.stem
