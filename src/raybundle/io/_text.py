"""Shared pieces of the text-file readers: reading the lines with a clear error, and telling numbers apart."""

from __future__ import annotations

import os

from raybundle.errors import InputError, MissingInputError


def read_lines(path: str | os.PathLike) -> list[str]:
    """The lines of a UTF-8 text file; MissingInputError when it is absent, InputError when it cannot be read."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read().splitlines()
    except FileNotFoundError:
        raise MissingInputError(path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read as text: {exc}") from None


def is_float(text: str) -> bool:
    """Whether ``float(text)`` succeeds."""
    try:
        float(text)
    except ValueError:
        return False
    return True
