"""``python -m pyvslam synth``: render a synthetic sequence with exact ground truth."""

from __future__ import annotations

import argparse

from ..datasets import synth


def register(subparsers: argparse._SubParsersAction) -> None:
    presets = "; ".join(f"{name}: {text}" for name, text in synth.PRESETS.items())
    parser = subparsers.add_parser(
        "synth",
        help="render a synthetic TUM-layout sequence with exact ground truth",
        description=f"Render a deterministic synthetic sequence. Presets: {presets}.",
    )
    parser.add_argument(
        "--out", required=True, help="output folder (new, empty, or an earlier synth output)"
    )
    parser.add_argument(
        "--preset", default="drive", help=f"one of {', '.join(synth.PRESETS)} (default drive)"
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"frames (default: the preset's whole path; {synth.DEFAULT_FRAMES} for the plain ones)",
    )
    parser.add_argument("--seed", type=int, default=0, help="texture/noise seed (default 0)")
    parser.add_argument(
        "--width", type=int, default=None, help="image width in pixels (default: the preset's)"
    )
    parser.add_argument(
        "--height", type=int, default=None, help="image height in pixels (default: the preset's)"
    )
    parser.add_argument(
        "--effects",
        default=None,
        help="imaging effects, comma-separated from "
        f"{','.join(synth.EFFECTS)}, or none or all (default: the preset's; the hand-held "
        "presets have all)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = synth.render(
        args.out,
        preset=args.preset,
        frames=args.frames,
        seed=args.seed,
        width=args.width,
        height=args.height,
        progress=not args.no_progress,
        imaging=synth.parse_effects(args.effects),
    )
    print(out)
    return 0
