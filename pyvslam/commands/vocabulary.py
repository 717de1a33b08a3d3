"""``python -m pyvslam vocabulary``: train a bag-of-words vocabulary on image folders."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "vocabulary",
        help="train a bag-of-binary-words vocabulary (place recognition) on images",
        description="Extract ORB with the odometry's extractor from image folders or sequences "
        "(a TUM folder, a KITTI sequence folder, a clip or image folder) and train a "
        "vocabulary tree by hierarchical k-majority clustering; writes a .npz file.",
    )
    parser.add_argument(
        "--images", nargs="+", required=True, metavar="PATH", help="image folders or sequences"
    )
    parser.add_argument("--out", required=True, help="vocabulary file to write (.npz)")
    parser.add_argument("--k", type=int, default=10, help="branching factor (default 10)")
    parser.add_argument("--levels", type=int, default=5, help="tree depth (default 5)")
    parser.add_argument(
        "--max-descriptors",
        type=int,
        default=200_000,
        help="cluster at most this many descriptors, drawn at random (default 200000; 0: all)",
    )
    parser.add_argument("--step", type=int, default=1, help="use every STEP-th image (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="subsample and seeding seed")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..place.training import train_from_images

    voc, summary = train_from_images(
        args.images,
        k=args.k,
        levels=args.levels,
        max_descriptors=args.max_descriptors or None,
        seed=args.seed,
        step=args.step,
    )
    out = voc.save(args.out)
    print(
        f"{out}: {summary.n_words} words (k={args.k}, levels={args.levels}) from "
        f"{summary.n_clustered} of {summary.n_descriptors} descriptors in "
        f"{len(summary.images)} images; ORB {summary.extract_s:.1f} s, "
        f"training {summary.train_s:.1f} s"
    )
    return 0
