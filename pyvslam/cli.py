"""Command line: ``python -m pyvslam <command>``.

Each command lives in :mod:`pyvslam.commands` as a small module with ``register(subparsers)``;
it only parses arguments and calls a public function. A known error (:class:`PyVslamError`)
is printed as one line and exits 1.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys

from .errors import PyVslamError, interrupt_in_chain

COMMANDS = ("run", "eval", "datasets", "download", "synth", "ablate", "view", "vocabulary")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pyvslam",
        description="Monocular ORB visual odometry with a texture-aware keypoint filter.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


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
    # SIGTERM ends a command the way Ctrl-C does, so partial results are kept the same way.
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return int(args.func(args) or 0)
    except PyVslamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (``... | head``): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:
        if interrupt_in_chain(exc) is None:
            raise
        # Ctrl-C or SIGTERM inside compiled code, reported as another error: still an interrupt.
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
