"""Reader for a camera calibration matrix K stored as text: three rows of three numbers (like the RBE549 seed's
``calibration.txt``), separated by spaces, tabs or commas."""

from __future__ import annotations

import os

import numpy as np

from raybundle.errors import InputError, MissingInputError


def read_calibration(path: str | os.PathLike) -> np.ndarray:
    """K (3, 3) from a text file; InputError naming the file and line for anything but a valid upper-triangular
    K with positive focal lengths and K[2] = (0, 0, 1)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    rows, lines = [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            text = line.split("#", 1)[0].replace(",", " ").strip()
            if not text:
                continue
            try:
                values = [float(v) for v in text.split()]
            except ValueError:
                raise InputError(path, f"expected three numbers, got {line.strip()!r}", number) from None
            if len(values) != 3 or not all(np.isfinite(values)):
                raise InputError(path, f"expected three finite numbers, got {line.strip()!r}", number)
            rows.append(values)
            lines.append(number)
    if len(rows) != 3:
        raise InputError(path, f"expected 3 rows of K, found {len(rows)}")
    K = np.array(rows)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(path, "the focal lengths K[0, 0] and K[1, 1] must be positive", lines[0])
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise InputError(path, "K must be upper triangular with last row 0 0 1", lines[2])
    return K
