"""``python -m pyvslam download TUM/fre1_room``: fetch a sequence from its authors' server."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "download",
        help="download a TUM RGB-D sequence (prints the steps for KITTI)",
        description="Download and unpack a TUM RGB-D sequence into DATA_ROOT/TUM/, resuming a "
        "partial download. KITTI's archives must be fetched by hand: the command says how.",
    )
    p.add_argument("name", help="sequence name, e.g. TUM/fre1_room (or fr1_room, freiburg1_room)")
    p.add_argument("--data-root", help="dataset folder (default: $PYVSLAM_DATA, else ./data)")
    p.add_argument(
        "--base-url", help="mirror to use instead of https://cvg.cit.tum.de/rgbd/dataset"
    )
    p.add_argument("--sha256", help="expected sha256 of the archive (hex)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ..datasets.download import download

    folder = download(
        args.name,
        data_root=args.data_root,
        base_url=args.base_url,
        sha256=args.sha256,
        progress=not args.no_progress,
    )
    print(f"{args.name} is ready in {folder}")
    return 0
