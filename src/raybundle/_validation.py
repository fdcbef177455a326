"""Shared argument checks: one helper for array shapes and one for each kind of scalar, so every public function
reports bad input alike."""

from __future__ import annotations

import numpy as np


def as_array(name: str, value, shape: tuple, dtype=np.float64, finite: bool = True) -> np.ndarray:
    """Convert ``value`` to an array of ``dtype`` and check its shape.

    ``shape`` holds ints for fixed sizes and ``None`` for free ones, e.g. ``(None, 3)`` for N×3 points.
    Raises ValueError naming the argument when the shape is wrong or (for floats) a value is NaN or inf.
    """
    # Written for speed (plain loops, dtype.kind, ndarray methods): RANSAC and the mapper call it ~10⁵ times a run.
    arr = np.asarray(value, dtype=dtype)
    ok = arr.ndim == len(shape)
    if ok:
        for s, n in zip(shape, arr.shape):  # noqa: B905 (the lengths are equal here)
            if s is not None and s != n:
                ok = False
                break
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} has a non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def check_indices(name: str, idx: np.ndarray, upper: int) -> None:
    """Raise ValueError if any entry of ``idx`` (any shape) lies outside [0, upper); the message names the first
    by its index (``name[3]``, or ``name[3, 1]`` for a 2-D array)."""
    idx = np.asarray(idx)
    if idx.size and (idx.min() < 0 or idx.max() >= upper):
        bad = tuple(int(i) for i in np.argwhere((idx < 0) | (idx >= upper))[0])
        where = ", ".join(map(str, bad))
        raise ValueError(f"{name}[{where}] = {int(idx[bad])} is out of range [0, {upper})")


def is_int(value) -> bool:
    """Whether ``value`` is a Python or numpy integer; bools are not, though Python counts them as ints."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def is_real(value) -> bool:
    """Whether ``value`` is a Python or numpy integer or float (not a bool, not complex); it may be inf or NaN."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool | np.bool_)
