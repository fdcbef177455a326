"""Readers for measurement matrices of tracked points (the input of ``raybundle.factorization``).

Formats, told apart by the extension:
- ``.mat`` (MATLAB v5/v7, read with ``scipy.io.loadmat``): variables ``Xs`` and ``Ys``, each frames × points, as in
  the CMU hotel / Tomasi–Kanade course data. MATLAB indexes pixels from 1, so by default 1 is subtracted to reach
  raybundle's convention (centre of the top-left pixel at (0, 0)).
- ``.npy``: W (2F, P) in the stacked layout (u rows of every frame, then v rows), or (F, P, 2) with (u, v) last.
- ``.txt``: a whitespace-separated (2F, P) matrix in the stacked layout, one row a line; blank lines and lines
  starting with ``#`` are skipped.
NaN marks a missing entry; an entry whose u or v is NaN is missing as a whole.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.io._text import is_float, max_decompressed_bytes


@dataclass
class TrackMatrix:
    """Tracked points: w (2F, P) with u rows of frames 0..F−1 then their v rows, NaN where missing;
    mask (F, P) bool, True where point p is observed in frame f."""

    w: np.ndarray
    mask: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.mask.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.mask.shape[1])

    @property
    def complete(self) -> bool:
        return bool(self.mask.all())


def _from_stacked(path: Path, w: np.ndarray) -> TrackMatrix:
    if w.ndim != 2 or w.shape[0] % 2 or w.size == 0:
        raise InputError(path, f"expected a (2F, P) matrix (u rows, then v rows), got shape {w.shape}")
    if np.isinf(w).any():
        bad = tuple(int(k) for k in np.argwhere(np.isinf(w))[0])
        raise InputError(path, f"infinite value at (row, column) {bad}; only NaN may mark a missing entry")
    f = w.shape[0] // 2
    mask = ~(np.isnan(w[:f]) | np.isnan(w[f:]))
    w = w.copy()
    w[np.vstack([~mask, ~mask])] = np.nan
    return TrackMatrix(w, mask)


def _numeric(path: Path, value, name: str) -> np.ndarray:
    arr = np.asarray(value)
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool) or np.iscomplexobj(arr):
        raise InputError(path, f"{name} must be a real numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def _read_mat(path: Path) -> np.ndarray:
    import scipy.io

    try:
        # The variable headers first: a compressed variable may declare (and inflate to) far more than the file.
        shapes = {name: shape for name, shape, _ in scipy.io.whosmat(path)}
        for name in ("Xs", "Ys"):
            if name in shapes and 8.0 * np.prod(shapes[name], dtype=np.float64) > max_decompressed_bytes():
                raise InputError(path, f"{name} declares shape {shapes[name]}, more than the "
                                       f"{max_decompressed_bytes() / 2**20:.0f} MiB allowed "
                                       "(RAYBUNDLE_MAX_DECOMPRESSED_MB)")
        data = scipy.io.loadmat(path, variable_names=["Xs", "Ys"])
    except InputError:
        raise
    except NotImplementedError as exc:  # scipy's message for v7.3 files
        raise InputError(path, "MATLAB v7.3 (HDF5) files are not supported; save with -v7") from exc
    except (scipy.io.matlab.MatReadError, ValueError, TypeError, OSError, EOFError) as exc:
        raise InputError(path, f"not a readable MATLAB file ({exc})") from exc
    missing = [k for k in ("Xs", "Ys") if k not in data]
    if missing:
        raise InputError(path, f"missing variable(s) {', '.join(missing)}: expected Xs and Ys (frames × points)")
    xs, ys = _numeric(path, data["Xs"], "Xs"), _numeric(path, data["Ys"], "Ys")
    if xs.ndim != 2 or xs.shape != ys.shape:
        raise InputError(path, f"Xs and Ys must be 2-D of equal shape (frames × points), got {xs.shape} and {ys.shape}")
    return np.vstack([xs, ys])


def _read_npy(path: Path) -> np.ndarray:
    try:
        # Memory-mapped first, so that a header declaring more data than the file holds fails before allocating.
        arr = np.array(np.load(path, mmap_mode="r", allow_pickle=False))
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(path, f"not a readable .npy array ({exc})") from exc
    arr = _numeric(path, arr, "the array")
    if arr.ndim == 3 and arr.shape[2] == 2:
        return np.vstack([arr[..., 0], arr[..., 1]])
    if arr.ndim != 2:
        raise InputError(path, f"expected shape (2F, P) or (F, P, 2), got {arr.shape}")
    return arr


def _read_txt(path: Path) -> np.ndarray:
    rows: list[list[float]] = []
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as exc:
        raise InputError(path, "not a text file") from exc
    for lineno, line in enumerate(lines, 1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        try:
            row = [float(v) for v in fields]
        except ValueError:
            bad = next(v for v in fields if not is_float(v))
            raise InputError(path, f"not a number: {bad!r}", line=lineno) from None
        if rows and len(row) != len(rows[0]):
            raise InputError(path, f"{len(row)} values, but the first row has {len(rows[0])}", line=lineno)
        rows.append(row)
    if not rows:
        raise InputError(path, "no data rows")
    return np.array(rows)



# Extension -> reader returning the stacked (2F, P) matrix.
READERS: dict[str, Callable[[Path], np.ndarray]] = {".mat": _read_mat, ".npy": _read_npy, ".txt": _read_txt}
# Formats whose pixel coordinates count from 1.
ONE_BASED_FORMATS = frozenset({".mat"})


def read_tracks(path: str | os.PathLike, one_based: bool | None = None) -> TrackMatrix:
    """Read a measurement matrix: ``TrackMatrix`` with w (2F, P) and mask (F, P).

    one_based: subtract 1 from every coordinate (files that index pixels from 1). None (default) means True for
    ``.mat`` (MATLAB) and False for ``.npy`` and ``.txt``. Raises MissingInputError if the file does not exist and
    InputError, naming the file (and the line for ``.txt``), for an unknown extension or malformed content.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(path)
    ext = path.suffix.lower()
    if ext not in READERS:
        raise InputError(path, f"unknown track format {ext or '(no extension)'!r}; expected one of {sorted(READERS)}")
    tracks = _from_stacked(path, READERS[ext](path))
    if ext in ONE_BASED_FORMATS if one_based is None else one_based:
        tracks.w -= 1.0
    return tracks
