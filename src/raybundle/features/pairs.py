"""Which image pairs to match: every pair (exhaustive) or each image with its next few (sequential, for video).

A registry ``PAIR_GENERATORS`` names them for the command line. Pairs are (i, j) image indices with i < j.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["PAIR_GENERATORS", "exhaustive_pairs", "sequential_pairs"]


def exhaustive_pairs(n: int) -> np.ndarray:
    """All n·(n − 1)/2 pairs of n images: (P, 2) int64 rows (i, j), i < j, in lexicographic order.

    Raises ValueError when n is not an integer >= 0.
    """
    n = _count("n", n, 0)
    i, j = np.triu_indices(n, k=1)
    return np.column_stack([i, j]).astype(np.int64)


def sequential_pairs(n: int, overlap: int = 10) -> np.ndarray:
    """Each of n images with its next ``overlap`` images: (P, 2) int64 rows (i, i + k), 1 ≤ k ≤ overlap, i + k < n,
    sorted by i then k. P = Σ_k max(n − k, 0). Raises ValueError when n < 0 or overlap < 1 (or not integers)."""
    n = _count("n", n, 0)
    overlap = _count("overlap", overlap, 1)
    k = np.arange(1, min(overlap, max(n - 1, 0)) + 1)
    i = np.arange(n)
    ii, kk = np.meshgrid(i, k, indexing="ij")
    keep = ii + kk < n
    return np.column_stack([ii[keep], (ii + kk)[keep]]).astype(np.int64)


PAIR_GENERATORS: dict[str, Callable[..., np.ndarray]] = {
    "exhaustive": exhaustive_pairs,
    "sequential": sequential_pairs,
}


def _count(name: str, value, lower: int) -> int:
    if not (isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_) and value >= lower):
        raise ValueError(f"{name} must be an integer >= {lower}, got {value!r}")
    return int(value)
