"""``python -m pyvslam view``: finished runs from their results folders, side by side in rerun."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="replay results folders in a rerun viewer (the viz extra)",
        description="Replay finished runs side by side in a rerun viewer: trajectory, keyframes, "
        "map and, from runs made with --viz or --rrd, each frame's keypoints by fate. With "
        'ground truth every run is Sim(3)-aligned to it. Needs pip install "pyvslam[viz]".',
    )
    p.add_argument("results", nargs="+", metavar="RESULTS_DIR", help="results folders of runs")
    p.add_argument(
        "--data-root",
        help="dataset folder, for the images and the ground truth "
        "(default: $PYVSLAM_DATA, else ./data)",
    )
    p.add_argument("--rrd", metavar="FILE", help="write the recording to FILE")
    p.add_argument(
        "--no-viewer",
        action="store_true",
        help="do not open a viewer (with --rrd, on a machine without a display)",
    )
    p.add_argument("--no-images", action="store_true", help="leave the images out")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ..viz.replay import view

    n = view(
        args.results,
        data_root=args.data_root,
        spawn=not args.no_viewer,
        rrd=args.rrd,
        images=not args.no_images,
    )
    print(
        f"replayed {len(args.results)} run(s), {n} frames" + (f": {args.rrd}" if args.rrd else "")
    )
    return 0
