"""Pieces shared by the subcommands: exit codes, argument types, output-path checks, error printing."""

from __future__ import annotations

import argparse
import sys

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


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
    """Create the folder of an output path; return an error message if the path cannot be written (a folder, a
    FIFO, a device, an unwritable folder; symlinks are followed)."""
    from raybundle.errors import InputError
    from raybundle.io.atomic import check_write_target

    try:
        check_write_target(path)
    except InputError as exc:
        return f"{flag} {exc}"
    return None


def check_outputs(paths: dict) -> str | None:
    """``prepare_output`` for every flag -> path (None ignored), and no two naming one file; an error message or
    None."""
    from raybundle.errors import InputError
    from raybundle.io.transaction import check_output_paths

    try:
        check_output_paths(paths)
    except InputError as exc:
        flag = next((f for f, p in paths.items() if p is not None and exc.path == str(p)), "")
        return f"{flag} {exc}".strip()
    return None


def fail(message: str, code: int) -> int:
    print(f"raybundle: error: {message}", file=sys.stderr)
    return code


def strict_json(value, where: str = "", replaced: list | None = None):
    """``value`` with every NaN or infinity replaced by None (JSON ``null``), so ``json.dump(allow_nan=False)``
    succeeds; the JSON paths replaced are appended to ``replaced``."""
    import math

    if isinstance(value, float) and not math.isfinite(value):
        if replaced is not None:
            replaced.append(where or "$")
        return None
    if isinstance(value, dict):
        return {k: strict_json(v, f"{where}.{k}" if where else str(k), replaced) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v, f"{where}[{i}]", replaced) for i, v in enumerate(value)]
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return strict_json(value.tolist(), where, replaced)
    return value


def write_json(path: str, report: dict, say=None) -> None:
    """Write a JSON report atomically (OSError propagates) and say so. Strict JSON: a NaN or infinity becomes
    ``null`` and its place is listed under ``"non_finite_values"`` with a message."""
    import json

    from raybundle.io.atomic import atomic_write

    with atomic_write(path) as fh:
        json.dump(strict_report(report), fh, indent=2, allow_nan=False)
    if say is not None:
        say(f"wrote {path}")


def strict_report(report: dict) -> dict:
    """The report as strict JSON data (see ``strict_json``), with a note of what was not finite."""
    replaced: list[str] = []
    clean = strict_json(report, "", replaced)
    if replaced:
        clean["non_finite_values"] = {"fields": replaced,
                                      "message": "these values were NaN or infinite and are written as null"}
    return clean
