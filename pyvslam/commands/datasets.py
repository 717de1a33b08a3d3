"""``python -m pyvslam datasets``: which sequences are registered, and which are on disk."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "datasets",
        help="list registered sequences and those present under the data root",
        description="List the sequences present under the data root (frames, MB on disk) and "
        "count the registered ones that are absent (download them with `download NAME`).",
    )
    p.add_argument("--data-root", help="dataset folder (default: $PYVSLAM_DATA, else ./data)")
    p.add_argument("--all", action="store_true", help="also list every absent registered name")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ..datasets import resolve_data_root
    from ..datasets.registry import format_listing, scan

    root = resolve_data_root(args.data_root)
    print(format_listing(scan(root), root, show_all=args.all))
    return 0
