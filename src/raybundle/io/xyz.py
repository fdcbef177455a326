"""Point clouds as plain arrays: whitespace-separated text columns (.xyz, .txt) and NumPy ``.npy`` files."""

from __future__ import annotations

import os

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.io._text import read_lines

__all__ = ["read_npy_points", "read_xyz"]


def read_xyz(path) -> np.ndarray:
    """points (N, 3) from the first three whitespace-separated columns of a text file ('#' comments, blank lines
    skipped; further columns such as colours or normals are ignored). Raises MissingInputError for a missing file
    and InputError naming the file and line for a row with fewer than 3 values or a bad or non-finite value."""
    path = os.fspath(path)
    lines = read_lines(path)
    rows = []
    for number, line in enumerate(lines, start=1):
        words = line.split("#", 1)[0].replace(",", " ").split()
        if not words:
            continue
        try:
            if len(words) < 3:
                raise ValueError
            xyz = [float(w) for w in words[:3]]
        except ValueError:
            what = f"expected at least 3 numbers X Y Z, got {line.strip()[:60]!r}"
            raise InputError(path, what, line=number) from None
        if not all(np.isfinite(xyz)):
            raise InputError(path, "non-finite coordinate", line=number)
        rows.append(xyz)
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def read_npy_points(path) -> np.ndarray:
    """points (N, 3) float64 from a ``.npy`` array of shape (N, 3) (pickles are refused). Raises
    MissingInputError for a missing file and InputError for an unreadable file, a wrong shape or non-finite
    values."""
    path = os.fspath(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise MissingInputError(path) from None
    except (OSError, ValueError) as exc:
        raise InputError(path, f"not a readable .npy array: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.issubdtype(arr.dtype, np.number):
        raise InputError(path, f"expected a numeric array of shape (N, 3), got {arr.shape} {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(path, f"row {int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])} is not finite")
    return arr
