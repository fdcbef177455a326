"""Nearest-neighbour descriptor matching by dense matrix products, with Lowe's ratio test and a mutual check.

Squared distances come from one BLAS product per block, ‖a − b‖² = ‖a‖² + ‖b‖² − 2·a·b (= 2 − 2·a·b for unit
descriptors), on float32 in blocks of rows of the first set so that memory stays bounded. Lowe's ratio test
(D. G. Lowe, IJCV 60(2), 2004, §7.1) keeps a match when the nearest neighbour is closer than ``ratio`` times the
second nearest; the mutual (cross) check keeps i → j only when i is also j's nearest neighbour in the first set, as
COLMAP's ``cross_check`` and OpenCV's ``BFMatcher(crossCheck=True)`` do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle._validation import is_int as _is_int
from raybundle._validation import is_real as _is_real

__all__ = ["MatchOptions", "match_descriptors"]

# Norms within this of 1 count as unit descriptors, whose squared norms need not be added to every distance.
_UNIT_TOL = 1e-3


@dataclass(frozen=True)
class MatchOptions:
    """How descriptors are matched.

    ratio: Lowe's ratio test: keep a match when d1 < ratio · d2 for the distances of the two nearest neighbours, in
        (0, 1]; 1 disables it. Default 0.8 (COLMAP's ``max_ratio``). With a single candidate the test passes.
    mutual: keep i → j only when i is j's nearest neighbour too (cross-check). Default True.
    max_distance: reject matches whose Euclidean descriptor distance exceeds this (for unit descriptors it lies in
        [0, 2]; COLMAP uses 0.7), or None for no limit. Default None.
    block_size: rows of the first descriptor set per matrix product; a block holds block_size × M float32
        distances (2048 × 8192: 64 MiB). Default 2048.
    """

    ratio: float = 0.8
    mutual: bool = True
    max_distance: float | None = None
    block_size: int = 2048

    def check(self) -> None:
        """Raise ValueError for a value out of range or of the wrong kind."""
        if not (_is_real(self.ratio) and 0.0 < self.ratio <= 1.0):
            raise ValueError(f"ratio must lie in (0, 1], got {self.ratio!r}")
        if not isinstance(self.mutual, bool | np.bool_):
            raise ValueError(f"mutual must be a bool, got {self.mutual!r}")
        if self.max_distance is not None and not (
                _is_real(self.max_distance) and math.isfinite(self.max_distance) and self.max_distance >= 0):
            raise ValueError(f"max_distance must be None or finite and >= 0, got {self.max_distance!r}")
        if not (_is_int(self.block_size) and self.block_size >= 1):
            raise ValueError(f"block_size must be an integer >= 1, got {self.block_size!r}")


def match_descriptors(d1, d2, options: MatchOptions | None = None) -> np.ndarray:
    """Match descriptors d1 (N, D) to d2 (M, D) (float32; SIFT has D = 128) -> matches (K, 2) int64 of (i, j).

    Each row i of d1 is matched to its nearest row j of d2 in Euclidean distance if it passes the ratio test, the
    mutual check and max_distance (see ``MatchOptions``). Rows are sorted by i; no i and (with ``mutual``) no j
    repeats. Ties in distance are broken towards the lower index; an exact duplicate of the nearest neighbour
    fails the ratio test, as it should: the match is ambiguous. Empty inputs give (0, 2).
    Raises ValueError for bad shapes, non-finite values or bad options.
    """
    opts = MatchOptions() if options is None else options
    if not isinstance(opts, MatchOptions):
        raise TypeError(f"options must be a MatchOptions, got {type(opts).__name__}")
    opts.check()
    a = np.ascontiguousarray(as_array("d1", d1, (None, None), dtype=np.float32))
    b = np.ascontiguousarray(as_array("d2", d2, (None, None), dtype=np.float32))
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"d1 and d2 must have the same descriptor length, got {a.shape[1]} and {b.shape[1]}")
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        return np.zeros((0, 2), dtype=np.int64)
    na2 = np.einsum("ij,ij->i", a, a)
    nb2 = np.einsum("ij,ij->i", b, b)
    # Unit descriptors (the package's SIFT) share ‖a‖² + ‖b‖² = 2, so −2·a·b ranks the distances alone and two
    # broadcast additions per block are saved.
    unit = bool(np.all(np.abs(na2 - 1) < _UNIT_TOL) and np.all(np.abs(nb2 - 1) < _UNIT_TOL))
    best = np.empty(n, dtype=np.int64)
    best_d2 = np.empty(n, dtype=np.float32)
    second_d2 = np.full(n, np.inf, dtype=np.float32)
    col_best_d2 = np.full(m, np.inf, dtype=np.float32)
    rows_all = np.arange(min(opts.block_size, n))
    for start in range(0, n, opts.block_size):
        stop = min(start + opts.block_size, n)
        rows = rows_all[:stop - start]
        # D = −2·a·bᵀ (+ ‖a‖² + ‖b‖² unless unit): the squared distances, less the constant 2 for unit descriptors.
        D = (-2.0 * a[start:stop]) @ b.T
        if not unit:
            D += nb2[None, :]
            D += na2[start:stop, None]
        if opts.mutual:
            # Column minima (a contiguous reduction; argmin over axis 0 is several times slower).
            np.minimum(col_best_d2, D.min(axis=0), out=col_best_d2)
        i_best = np.argmin(D, axis=1)
        best[start:stop] = i_best
        best_d2[start:stop] = D[rows, i_best]
        if m > 1:
            D[rows, i_best] = np.inf
            second_d2[start:stop] = D.min(axis=1)
    if opts.mutual:
        # i is j's nearest neighbour when its distance to j is the column minimum; among exact ties the lowest i
        # wins, as argmin would choose.
        keep_mutual = best_d2 <= col_best_d2[best]
    offset = np.float32(2.0) if unit else np.float32(0.0)
    # Rounding can make a squared distance slightly negative; distances are ≥ 0.
    best_d2 = np.maximum(best_d2 + offset, 0.0)
    second_d2 = np.maximum(second_d2 + offset, 0.0)
    keep = best_d2 < np.float32(opts.ratio) ** 2 * second_d2 if opts.ratio < 1.0 else np.ones(n, dtype=bool)
    if m == 1:
        keep[:] = True  # one candidate: no second neighbour to be confused with
    if opts.max_distance is not None:
        keep &= best_d2 <= np.float32(opts.max_distance) ** 2
    if opts.mutual:
        keep &= keep_mutual
    i = np.flatnonzero(keep)
    if opts.mutual:
        _, first = np.unique(best[i], return_index=True)  # the first of tied rows: i is ascending
        i = np.sort(i[first])
    return np.column_stack([i, best[i]]).astype(np.int64)
