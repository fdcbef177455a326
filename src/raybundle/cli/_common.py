"""Pieces shared by the subcommands: exit codes, argument types, output-path checks, error printing."""

from __future__ import annotations

import argparse
import sys

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def message_channel(quiet: bool):
    """The one channel for a subcommand's progress messages: ``logging``'s "raybundle" logger, printed to standard
    output as plain lines (nothing but warnings when quiet). Returns the logger's ``info``, which the stages take
    as their ``say`` callback, so the library's own log records and the CLI's lines come out the same way."""
    import logging

    class _Stdout(logging.StreamHandler):
        # Looked up at each record, so that a replaced sys.stdout (a test's capture, a redirect) gets the lines.
        @property
        def stream(self):
            return sys.stdout

        @stream.setter
        def stream(self, value):
            pass

    logger = logging.getLogger("raybundle")
    if not any(isinstance(h, logging.StreamHandler) and type(h).__name__ == "_Stdout" for h in logger.handlers):
        handler = _Stdout()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.propagate = False
    logger.setLevel(logging.WARNING if quiet else logging.INFO)
    # One line per adjustment (the mapper runs hundreds) would bury the stage messages; the solver's records stay
    # available to whoever lowers this level.
    logging.getLogger("raybundle.optim").setLevel(logging.WARNING)
    return logging.getLogger("raybundle.cli").info


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got {text}")
    return value


def prepare_output(flag: str, path: str) -> str | None:
    """Create the folder of an output path; return an error message if the path cannot be written."""
    import os

    if os.path.isdir(path):
        return f"{flag} {path}: is a folder, expected a file name"
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as exc:
        return f"{flag} {path}: cannot create its folder ({exc.strerror or exc})"
    if not os.access(os.path.dirname(os.path.abspath(path)), os.W_OK):
        return f"{flag} {path}: its folder is not writable"
    return None


def fail(message: str, code: int) -> int:
    print(f"raybundle: error: {message}", file=sys.stderr)
    return code


def write_json(path: str, report: dict, say=None) -> None:
    """Write a JSON report atomically (OSError propagates) and say so."""
    import json

    from raybundle.io.atomic import atomic_write

    with atomic_write(path) as fh:
        json.dump(report, fh, indent=2)
    if say is not None:
        say(f"wrote {path}")
