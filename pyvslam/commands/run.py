"""``python -m pyvslam run``: the odometry over one sequence (the demo clip by default)."""

from __future__ import annotations

import argparse
import sys

from ..config import parse_key_values
from ..configs import load_config_source


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run the visual odometry on a sequence (default: the demo clip in data/)",
        description="Run the monocular ORB visual odometry. With no --seq, --images or --video "
        "it runs the demo clip shipped in data/demo (KITTI 07, 100 frames).",
    )
    src = p.add_argument_group("input")
    src.add_argument("--seq", help="sequence name, e.g. KITTI/07 or TUM/fre1_room")
    src.add_argument("--data-root", help="dataset folder (default: $PYVSLAM_DATA, else ./data)")
    src.add_argument("--images", help="a folder of images (needs --camera)")
    src.add_argument("--video", help="a video file (needs --camera)")
    src.add_argument("--camera", help="camera file in ORB-SLAM3 settings YAML format")
    src.add_argument("--max-frames", type=int, help="stop after this many frames")
    src.add_argument("--blackout", metavar="FIRST-LAST",
                     help="replace these frames (both included) by black images, e.g. 60-64")
    flt = p.add_argument_group("keypoint filter")
    flt.add_argument("--filter", default="none",
                     help="none | ggcm | yolo | synth_mask | module:Class")
    flt.add_argument("--filter-arg", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                     help="filter arguments, e.g. classes=6 (repeatable)")
    run = p.add_argument_group("run")
    run.add_argument("--config", help="a preset name (e.g. realtime) or a YAML file "
                     "overriding the default configuration")
    run.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                     help="override one config value, e.g. features.n_features=1500")
    run.add_argument("--seed", type=int, default=0, help="seed (same seed, same trajectory)")
    run.add_argument("--out", help="results folder (default: results/<seq>/<filter>/<time>/)")
    run.add_argument("--overwrite", action="store_true", help="reuse a folder holding a run")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    view = p.add_argument_group("viewer (needs the viz extra: pip install \"pyvslam[viz]\")")
    view.add_argument("--viz", action="store_true", help="stream the run to a rerun viewer")
    view.add_argument("--rrd", metavar="FILE", help="write the rerun recording to FILE")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ..api import run

    overrides: dict = {}
    if args.config:
        overrides.update(load_config_source(args.config))
    overrides.update(parse_key_values(args.set, "--set"))
    result = run(
        args.seq,
        data_root=args.data_root,
        images=args.images,
        video=args.video,
        camera=args.camera,
        filter=args.filter,
        filter_args=parse_key_values(args.filter_arg, "--filter-arg"),
        config=overrides or None,
        seed=args.seed,
        out=args.out,
        overwrite=args.overwrite,
        max_frames=args.max_frames,
        progress=not args.no_progress,
        viz=args.viz,
        rrd=args.rrd,
        blackout=args.blackout,
    )
    print(result.summary())
    if result.ate is not None:
        print(result.ate.summary())
    print(f"results: {result.out_dir}")
    reason = result.failure()
    if reason is not None:  # the results are written, but a run that posed nothing failed
        print(f"error: {reason}", file=sys.stderr)
        return 1
    return 0
