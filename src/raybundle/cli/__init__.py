"""The raybundle command line: subcommands named after the stage functions they call.

Exit codes: 0 success, 1 solver failure, 2 bad input. Each subcommand lives in its own module of this package and
registers its parser builder in ``SUBCOMMANDS``. Heavy imports happen inside the subcommands, so that ``--help`` and
argument errors answer at once.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from raybundle._version import __version__
from raybundle.cli import align, ba, calibrate, factorize, nerf, sfm, warmup
from raybundle.cli._common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, fail

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILURE", "EXIT_OK", "SUBCOMMANDS", "build_parser", "main"]

SUBCOMMANDS: dict[str, Callable] = {
    "ba": ba.add_parser,
    "sfm": sfm.add_parser,
    "align": align.add_parser,
    "factorize": factorize.add_parser,
    "calibrate": calibrate.add_parser,
    "warmup": warmup.add_parser,
    "nerf": nerf.add_parser,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="raybundle", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"raybundle {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS.values():
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except KeyboardInterrupt:
        return fail("interrupted", 130)
