"""The raybundle command line: subcommands named after the stage functions they call.

Exit codes: 0 success, 1 solver failure, 2 bad input, 130 interrupted (Ctrl-C). No traceback reaches the user
unless ``--debug`` is given. Each subcommand lives in its own module of this package and
registers its parser builder in ``SUBCOMMANDS``. Heavy imports happen inside the subcommands, so that ``--help`` and
argument errors answer at once.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from raybundle._version import __version__
from raybundle.cli import align, ba, calibrate, factorize, mesh, mvs, nerf, report, sfm, triangulate, view, warmup
from raybundle.cli._common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, fail

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILURE", "EXIT_INTERRUPTED", "EXIT_OK", "SUBCOMMANDS", "build_parser", "main"]

SUBCOMMANDS: dict[str, Callable] = {
    "ba": ba.add_parser,
    "sfm": sfm.add_parser,
    "align": align.add_parser,
    "factorize": factorize.add_parser,
    "calibrate": calibrate.add_parser,
    "warmup": warmup.add_parser,
    "mvs": mvs.add_parser,
    "triangulate": triangulate.add_parser,
    "report": report.add_parser,
    "view": view.add_parser,
    "mesh": mesh.add_parser,
    "nerf": nerf.add_parser,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="raybundle", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"raybundle {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error")
    for add in SUBCOMMANDS.values():
        add(sub)
    for subparser in sub.choices.values():  # accepted after the subcommand too
        subparser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                               help="show the traceback of an unexpected error")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from raybundle.errors import InputError

    try:
        return args.run(args)
    except KeyboardInterrupt:
        return fail("interrupted", EXIT_INTERRUPTED)
    except InputError as exc:  # a reader's error that a subcommand did not catch is still bad input
        if args.debug:
            raise
        return fail(str(exc), EXIT_BAD_INPUT)
    except MemoryError:
        if args.debug:
            raise
        return fail("out of memory; try smaller inputs (--max-image-size) or fewer --threads", EXIT_FAILURE)
    except Exception as exc:
        if args.debug:
            raise
        return fail(f"unexpected error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
                    EXIT_FAILURE)
