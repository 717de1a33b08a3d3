"""``python -m semantic_filter patches | show`` (and the YOLO commands when their module is there).

Each command only parses its arguments and calls a public function of the package.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from pathlib import Path

from .ggcm import GgcmError
from .patches import PAPER_TABLE2, collect_patches, format_ratio_table, progress_bar


def _open(args: argparse.Namespace):
    from pyvslam.datasets import open_sequence  # the public loader API, not pyvslam internals

    return open_sequence(args.seq, data_root=args.data_root)


def _patches(args: argparse.Namespace) -> int:
    seq = _open(args)
    frames = ((f.index, f.image) for f in progress_bar(seq, f"patches {args.seq}"))
    ps = collect_patches(
        frames, every=args.every, n=args.n, l=args.l, th=args.th, n_features=args.n_features
    )
    ps.save(args.out)
    textured = int((ps.cls > 0).sum())
    print(
        f"{args.seq}: {len(ps)} patches from {len(set(ps.frame.tolist()))} frame pairs "
        f"({len(ps) - textured} of class 0 left out of the ratios); wrote {args.out}"
    )
    print(format_ratio_table(ps.class_ratios(), PAPER_TABLE2 if args.l == 16 else None))
    return 0


# What matplotlib writes without extra packages; checked first so a wrong name fails at once.
PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pdf", ".svg")


def _show(args: argparse.Namespace) -> int:
    from .show import show_classes

    if Path(args.out).suffix.lower() not in PICTURE_SUFFIXES:
        raise GgcmError(f"--out {args.out}: expected a {', '.join(PICTURE_SUFFIXES)} file name")
    try:
        drop = [int(c) for c in args.classes.split(",")] if args.classes else None
    except ValueError:
        raise GgcmError(f"--classes must be like 6 or 5,6, got {args.classes!r}") from None
    if args.image:
        import cv2

        keypoints = None  # plain ORB: an image has no odometry
        image = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if image is None:
            raise GgcmError(f"{args.image}: not found or not an image")
        what = Path(args.image).name
    elif args.seq:
        from pyvslam.odometry import VisualOdometry  # the public per-frame API

        seq = _open(args)
        if not 0 <= args.frame < len(seq):
            raise GgcmError(f"--frame {args.frame}: {args.seq} has frames 0..{len(seq) - 1}")
        frame = seq.frame(args.frame)
        image = frame.image
        what = f"{args.seq} frame {args.frame}"
        # the keypoints a run of the odometry hands its filter (repeated texture left out)
        kps = VisualOdometry(seq.camera).prepare(frame).keypoints
        keypoints = (kps.points_xy, kps.sizes)
    else:
        raise GgcmError("show needs --image IMG or --seq NAME [--frame I]")
    stats = show_classes(
        image,
        args.out,
        drop=drop,
        l=args.l,
        th=args.th,
        n=args.n,
        title=f"{what}: GGCM-E classes (l={args.l}, th={args.th}, n={args.n})",
        keypoints=keypoints,
    )
    print(
        f"{what}: class counts {stats['class_counts']}, dropped {stats['dropped']}; wrote {args.out}"
    )
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data-root", help="folder holding TUM/ and KITTI/ (default $PYVSLAM_DATA or ./data)"
    )
    p.add_argument("--n", type=int, default=33, help="patch side in pixels")
    p.add_argument("--l", type=int, default=16, help="regions per patch (9, 16, 25)")
    p.add_argument("--th", type=float, default=0.25, help="energy threshold of a textured region")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m semantic_filter", description="GGCM-E semantic patches and filters."
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("patches", help="semantic patches from RANSAC inliers of frame pairs")
    p.add_argument("--seq", required=True, help="sequence name, e.g. KITTI/07")
    p.add_argument("--out", required=True, help="folder for patches.npy, index.csv, meta.json")
    p.add_argument("--every", type=int, default=1, help="K: pair frames K apart")
    p.add_argument("--n-features", type=int, default=2000, help="ORB keypoints per frame")
    _common(p)
    p.set_defaults(func=_patches)
    p = sub.add_parser("show", help="draw keypoints coloured by class, dropped ones crossed")
    p.add_argument("--image", help="an image file")
    p.add_argument("--seq", help="or a sequence name ...")
    p.add_argument("--frame", type=int, default=0, help="... and a frame index")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--classes", default=None, help="classes to drop, e.g. 6 or 5,6 (default: top)")
    _common(p)
    p.set_defaults(func=_show)
    try:  # the YOLO commands (dataset, train, val, export) live in their own module
        importlib.import_module(".yolo_cli", __package__).register(sub)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.yolo_cli":
            raise
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (GgcmError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # pyvslam's own errors (a missing sequence) are one line too
        if type(exc).__module__.startswith("pyvslam"):
            print(f"error: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
