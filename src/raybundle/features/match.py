"""Nearest-neighbour descriptor matching by dense matrix products, with Lowe's ratio test and a mutual check.

Squared distances come from BLAS products, ‖a − b‖² = ‖a‖² + ‖b‖² − 2·a·b, on float32 in blocks of rows of the
first set so that memory stays bounded; a numba kernel reads each block once for the row and column minima
(``raybundle.features._match_kernels``). Lowe's ratio test (D. G. Lowe, IJCV 60(2), 2004, §7.1) keeps a match when
the nearest neighbour is closer than ``ratio`` times the second nearest; the mutual (cross) check keeps i → j only
when i is also j's nearest neighbour in the first set, as COLMAP's ``cross_check`` and OpenCV's
``BFMatcher(crossCheck=True)`` do.

Large sets are first compared in a projected space: P, the top ``prefilter_dim`` principal directions of the
descriptors (orthonormal columns), gives ‖Pᵀa − Pᵀb‖² ≤ ‖a − b‖² for every pair, so the projected distances are
lower bounds at a quarter of the product's cost (32 of 128 dimensions). Each row keeps its few nearest columns in
the projection; their exact distances, with the projected distance of the next column bounding all the others,
decide the ratio test for almost every row (all but ~2 % of 8192 RootSIFT rows), and the per-column projected
minima decide the mutual check for almost every match. Only the rows and columns that the bounds leave open get
more exact distances: those whose projected distances fall within the range that matters. The matches are
therefore those of the brute-force search (up to float32 rounding of near-ties).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle._validation import is_int as _is_int
from raybundle._validation import is_real as _is_real
from raybundle.features import _match_kernels as kern

__all__ = ["MatchOptions", "PreparedDescriptors", "descriptor_basis", "match_descriptors", "match_prepared"]

# Norms within this of 1 count as unit descriptors, whose squared norms need not be added to every distance.
_UNIT_TOL = 1e-3
# Below this many rows or columns the projected prefilter does not pay for its extra steps (measured break-even:
# ~1000 × 1000 RootSIFT), and below the second not for the basis either when it serves a single pair (~5 ms).
_PREFILTER_MIN_SIZE = 1024
_PREFILTER_MIN_SIZE_ONE_PAIR = 2048
# Rows sampled to estimate the principal directions (a 128 × 128 covariance and eigh: ~5 ms).
_BASIS_SAMPLE = 2048
# A block of distances of at most this many bytes stays in the last-level cache between the product that writes
# it and the scan that reads it: 8192 × 8192 RootSIFT took 117 ms a pair in blocks of 512 rows (16 MiB), 105 ms in
# blocks of 128 (4 MiB); 3k × 3k pairs (5 MiB at 512 rows) were the same either way.
_BLOCK_BYTES = 4 << 20
# Fewer rows than this make the products themselves slow.
_MIN_BLOCK_ROWS = 32
# Allowance for float32 rounding in the projected distances, relative to the mean squared norm (1 for unit
# descriptors, whose squared distances are ≤ 4): a hundred times the rounding error, far below any distance gap
# that matters.
_BOUND_EPS = 1e-4


@dataclass(frozen=True)
class MatchOptions:
    """How descriptors are matched.

    ratio: Lowe's ratio test: keep a match when d1 < ratio · d2 for the distances of the two nearest neighbours, in
        (0, 1]; 1 disables it. Default 0.8 (COLMAP's ``max_ratio``). With a single candidate the test passes.
    mutual: keep i → j only when i is j's nearest neighbour too (cross-check). Default True.
    max_distance: reject matches whose Euclidean descriptor distance exceeds this (for unit descriptors it lies in
        [0, 2]; COLMAP uses 0.7), or None for no limit. Default None.
    block_size: rows of the first descriptor set per matrix product at most; a block holds block_size × M float32
        distances (512 × 8192: 16 MiB), and fewer rows are taken where a block would pass 4 MiB (a cache's
        worth; at least 32 rows). Default 512.
    prefilter_dim: dimensions of the projected search that bounds the distances (see the module notes); 0 searches
        by brute force only. It changes the time, not the matches. Default 32.
    prefilter_candidates: columns per row whose exact distance the projected search asks for. Default 8.
    """

    ratio: float = 0.8
    mutual: bool = True
    max_distance: float | None = None
    block_size: int = 512
    prefilter_dim: int = 32
    prefilter_candidates: int = 8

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
        if not (_is_int(self.prefilter_dim) and self.prefilter_dim >= 0):
            raise ValueError(f"prefilter_dim must be an integer >= 0, got {self.prefilter_dim!r}")
        if not (_is_int(self.prefilter_candidates) and self.prefilter_candidates >= 1):
            raise ValueError(f"prefilter_candidates must be an integer >= 1, got {self.prefilter_candidates!r}")


@dataclass(eq=False)
class PreparedDescriptors:
    """One descriptor set ready for ``match_prepared``: what every pair with it would compute again.

    desc (N, D) float32 C-contiguous; norm2 (N,) float64 squared norms; unit: all norms within 1e-3 of 1; proj
    (N, d) float32 = desc · basis and proj_norm2 (N,) float32 its squared norms, or None without a basis.
    """

    desc: np.ndarray
    norm2: np.ndarray
    unit: bool
    proj: np.ndarray | None = None
    proj_norm2: np.ndarray | None = None

    @classmethod
    def of(cls, desc, basis: np.ndarray | None = None) -> PreparedDescriptors:
        """desc (N, D) float32 (validated by the caller), basis (D, d) float32 with orthonormal columns or None."""
        desc = np.ascontiguousarray(desc, dtype=np.float32)
        norm2 = np.einsum("ij,ij->i", desc, desc, dtype=np.float64)
        unit = bool(np.all(np.abs(norm2 - 1) < _UNIT_TOL))
        if basis is None:
            return cls(desc, norm2, unit)
        proj = np.ascontiguousarray(desc @ basis)
        return cls(desc, norm2, unit, proj, np.einsum("ij,ij->i", proj, proj))

    def __len__(self) -> int:
        return int(self.desc.shape[0])


def descriptor_basis(sets: Sequence[np.ndarray], options: MatchOptions | None = None) -> np.ndarray | None:
    """The top ``options.prefilter_dim`` principal directions of the descriptors: (D, d) float32, orthonormal
    columns, from an even sample of at most 2048 rows over all sets; None when the prefilter is off
    (prefilter_dim 0 or ≥ D) or there are fewer than two rows. Any orthonormal basis keeps the matches exact; the
    principal one makes the projected distances tight, so that few rows need the exact search."""
    opts = MatchOptions() if options is None else options
    sets = [np.asarray(s) for s in sets if len(s)]
    if not sets:
        return None
    dim = sets[0].shape[1]
    total = sum(len(s) for s in sets)
    if not 0 < opts.prefilter_dim < dim or total < 2:
        return None
    step = max(1, total // _BASIS_SAMPLE)
    # Every step-th row of the concatenation, without building it.
    sample, offset = [], 0
    for s in sets:
        first = (-offset) % step
        sample.append(s[first::step])
        offset += len(s)
    x = np.concatenate(sample).astype(np.float64)
    x -= x.mean(axis=0)
    _, vectors = np.linalg.eigh(x.T @ x)
    return np.ascontiguousarray(vectors[:, ::-1][:, :opts.prefilter_dim], dtype=np.float32)


def _use_prefilter(n: int, m: int, dim: int, opts: MatchOptions, min_size: int = _PREFILTER_MIN_SIZE) -> bool:
    return 0 < opts.prefilter_dim < dim and min(n, m) >= min_size and m > opts.prefilter_candidates


def match_descriptors(d1, d2, options: MatchOptions | None = None) -> np.ndarray:
    """Match descriptors d1 (N, D) to d2 (M, D) (float32; SIFT has D = 128) -> matches (K, 2) int64 of (i, j).

    Each row i of d1 is matched to its nearest row j of d2 in Euclidean distance if it passes the ratio test, the
    mutual check and max_distance (see ``MatchOptions``). Rows are sorted by i; no i and (with ``mutual``) no j
    repeats. Ties in distance are broken towards the lower index (in the brute-force product float32 rounding
    may split two equal rows); an exact duplicate of the nearest neighbour fails the ratio test, as it should:
    the match is ambiguous. Empty inputs give (0, 2). The result is that of the brute-force search whether or not
    the projected prefilter (``MatchOptions.prefilter_dim``, for sets of 2048 rows or more here, 1024 in
    ``raybundle.features.verify.match_images``, which prepares each image once) runs.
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
    use = _use_prefilter(len(a), len(b), a.shape[1], opts, _PREFILTER_MIN_SIZE_ONE_PAIR)
    basis = descriptor_basis([a, b], opts) if use else None
    return match_prepared(PreparedDescriptors.of(a, basis), PreparedDescriptors.of(b, basis), opts)



def match_prepared(p1: PreparedDescriptors, p2: PreparedDescriptors, options: MatchOptions) -> np.ndarray:
    """``match_descriptors`` on prepared sets (checked options; both projected by the same basis, or neither):
    the prefiltered search when both carry projections and are large enough, else the brute-force one."""
    if p1.desc.shape[1] != p2.desc.shape[1]:
        raise ValueError(f"d1 and d2 must have the same descriptor length, got {p1.desc.shape[1]} and "
                         f"{p2.desc.shape[1]}")
    n, m = len(p1), len(p2)
    if n == 0 or m == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if p1.proj is not None and p2.proj is not None and _use_prefilter(n, m, p1.desc.shape[1], options):
        best, best_d2, keep, keep_mutual = _search_prefiltered(p1, p2, options)
    else:
        best, best_d2, keep, keep_mutual = _search_exact(p1, p2, options)
    if options.max_distance is not None:
        keep &= best_d2 <= np.float32(options.max_distance) ** 2
    if options.mutual:
        keep &= keep_mutual
    i = np.flatnonzero(keep)
    if options.mutual:
        _, first = np.unique(best[i], return_index=True)  # the first of tied rows: i is ascending
        i = np.sort(i[first])
    return np.column_stack([i, best[i]]).astype(np.int64)


def _block_rows(n: int, m: int, block_size: int) -> int:
    """Rows per block of an n × m product: block_size, or fewer to keep the block within ``_BLOCK_BYTES``."""
    return max(1, min(block_size, n, max(_MIN_BLOCK_ROWS, _BLOCK_BYTES // (4 * max(m, 1)))))


def _blocks(n: int, rows: int):
    for start in range(0, n, rows):
        yield start, min(start + rows, n)


def _search_exact(p1: PreparedDescriptors, p2: PreparedDescriptors, opts: MatchOptions):
    """Brute force: per row of p1 the nearest column, its squared distance (float32), whether it passes the ratio
    test and whether the row is its column's nearest (None without ``mutual``; the lowest such row among exact
    ties is taken by the caller)."""
    a, b = p1.desc, p2.desc
    n, m = len(a), len(b)
    # Unit descriptors (the package's SIFT) share ‖a‖² + ‖b‖² = 2, so −2·a·b ranks the distances alone and the
    # norms need not be added.
    unit = p1.unit and p2.unit
    na2 = np.zeros(n, np.float32) if unit else p1.norm2.astype(np.float32)
    nb2 = np.zeros(m, np.float32) if unit else p2.norm2.astype(np.float32)
    top_val = np.empty((n, 2), np.float32)
    top_idx = np.empty((n, 2), np.int64)
    col_min1, col_min2 = _column_stats(m)
    bt = b.T
    rows = _block_rows(n, m, opts.block_size)
    G = np.empty((rows, m), np.float32)
    for start, stop in _blocks(n, rows):
        g = G[:stop - start]
        np.matmul(np.float32(-2.0) * a[start:stop], bt, out=g)
        kern.scan_block(g, na2[start:stop], nb2, top_val[start:stop], top_idx[start:stop], col_min1, col_min2,
                        opts.mutual)
    best = top_idx[:, 0]
    offset = np.float32(2.0) if unit else np.float32(0.0)
    best_raw = top_val[:, 0]
    # i is j's nearest neighbour when its distance to j is the column minimum.
    keep_mutual = best_raw <= col_min1[best] if opts.mutual else None
    # Rounding can make a squared distance slightly negative; distances are ≥ 0.
    best_d2 = np.maximum(best_raw + offset, 0.0)
    if opts.ratio < 1.0 and m > 1:
        second_d2 = np.maximum(top_val[:, 1] + offset, 0.0)
        ratio_pass = best_d2 < np.float32(opts.ratio) ** 2 * second_d2
    else:
        ratio_pass = np.ones(n, dtype=bool)  # with one candidate there is no second neighbour to confuse it with
    return best, best_d2, ratio_pass, keep_mutual


def _column_stats(m: int):
    return np.full(m, kern.BIG, np.float32), np.full(m, kern.BIG, np.float32)


def _search_prefiltered(p1: PreparedDescriptors, p2: PreparedDescriptors, opts: MatchOptions):
    """The projected search, completed exactly where its bounds leave the ratio test or the mutual check open.
    Returns what ``_search_exact`` does (best and best_d2 only matter where the ratio test passes)."""
    a, b = p1.desc, p2.desc
    n, m = len(a), len(b)
    k = opts.prefilter_candidates
    top_val = np.empty((n, k + 1), np.float32)
    top_idx = np.empty((n, k + 1), np.int64)
    col_min1, col_min2 = _column_stats(m)
    pbt = p2.proj.T
    rows = _block_rows(n, m, opts.block_size)
    G = np.empty((rows, m), np.float32)
    for start, stop in _blocks(n, rows):
        g = G[:stop - start]
        np.matmul(np.float32(-2.0) * p1.proj[start:stop], pbt, out=g)
        kern.scan_block(g, p1.proj_norm2[start:stop], p2.proj_norm2, top_val[start:stop], top_idx[start:stop],
                        col_min1, col_min2, opts.mutual)
    use_ratio = opts.ratio < 1.0
    ratio2 = float(np.float32(opts.ratio) ** 2)
    eps = _BOUND_EPS * max(0.5 * (float(p1.norm2.max()) + float(p2.norm2.max())), 1e-12)
    best = np.empty(n, np.int64)
    slot = np.empty(n, np.int64)
    best_d2 = np.empty(n, np.float64)
    second_d2 = np.empty(n, np.float64)
    decision = np.empty(n, np.int8)
    kern.rerank(a, b, p1.norm2, p2.norm2, top_idx[:, :k], top_val[:, k], ratio2, use_ratio, eps, best, slot,
                best_d2, second_d2, decision)
    ratio_pass = decision == kern.ACCEPT
    open_rows = np.flatnonzero(decision == kern.UNDECIDED)
    if len(open_rows):
        # The nearest two columns have exact distances of at most e2 (the second smallest over the candidates;
        # e1 without the ratio test), hence projected ones too: those columns are all that need exact distances.
        limit = second_d2[open_rows] if use_ratio else best_d2[open_rows]
        _resolve_rows(p1, p2, open_rows, limit + eps, opts, best, best_d2, ratio_pass, ratio2)
        slot[open_rows] = -1
    keep_mutual = None
    if opts.mutual:
        keep_mutual = np.zeros(n, dtype=bool)
        rows = np.flatnonzero(ratio_pass)
        cols = best[rows]
        # The projected distance of every other row to column j bounds its exact one from below: the match is
        # mutual when even the smallest of them exceeds this row's distance. That smallest is the column's second
        # smallest when this row's own projected value (the very float32 the column saw) is the column's
        # smallest, else the smallest; unknown own values (rows resolved above) take the smallest, a lower
        # bound either way.
        own = np.where(slot[rows] >= 0, top_val[rows, np.maximum(slot[rows], 0)], np.float32(np.inf))
        others = np.where(own <= col_min1[cols], col_min2[cols], col_min1[cols]).astype(np.float64)
        sure = others - eps > best_d2[rows]
        keep_mutual[rows[sure]] = True
        unsure = ~sure
        if np.any(unsure):
            keep_mutual[rows[unsure]] = _mutual_exact(p1, p2, rows[unsure], cols[unsure],
                                                      best_d2[rows[unsure]] + eps, opts)
    return best, np.maximum(best_d2, 0.0).astype(np.float32), ratio_pass, keep_mutual


def _within(pq: PreparedDescriptors, pt: PreparedDescriptors, queries: np.ndarray, limit: np.ndarray):
    """(query position, target) pairs whose projected squared distance is at most limit[query] (which includes
    the rounding allowance), or None when they are more than a quarter of all pairs (brute force is then
    cheaper)."""
    g = (np.float32(-2.0) * pq.proj[queries]) @ pt.proj.T
    q, t, ok = kern.pairs_within(g, pq.proj_norm2[queries], pt.proj_norm2, limit.astype(np.float32), g.size // 4)
    return (q, t) if ok else None


def _resolve_rows(p1, p2, rows, limit, opts, best, best_d2, ratio_pass, ratio2) -> None:
    """The exact nearest and second nearest column of each of ``rows`` and its ratio test, written in place."""
    found = _within(p1, p2, rows, limit)
    if found is None:
        sub = PreparedDescriptors(p1.desc[rows], p1.norm2[rows], p1.unit)
        b_best, b_d2, b_pass, _ = _search_exact(sub, p2, MatchOptions(ratio=opts.ratio, mutual=False,
                                                                     block_size=opts.block_size))
        best[rows], best_d2[rows], ratio_pass[rows] = b_best, b_d2, b_pass
        return
    q, t = found
    d = np.empty(len(q))
    kern.pair_d2(p1.desc, p2.desc, p1.norm2, p2.norm2, rows[q], t, d)
    # Every row has its two candidates among the pairs (their projected distances are below their exact ones).
    n = len(rows)
    near, d1, d2, present = np.empty(n, np.int64), np.empty(n), np.empty(n), np.zeros(n, bool)
    kern.nearest_two(q, t, d, near, d1, d2, present)
    got = rows[present]
    best[got] = near[present]
    best_d2[got] = d1[present]
    ratio_pass[got] = d1[present] < ratio2 * d2[present] if opts.ratio < 1.0 else True


def _mutual_exact(p1, p2, rows, cols, limit, opts) -> np.ndarray:
    """Whether each row is a nearest row of its column (rows[e] → cols[e]), exactly: over the rows whose projected
    distance to the column is within limit[e] (at least the row's own exact distance, plus rounding)."""
    uniq, where = np.unique(cols, return_inverse=True)
    col_limit = np.zeros(len(uniq))
    np.maximum.at(col_limit, where, limit)
    found = _within(p2, p1, uniq, col_limit)
    if found is None:
        sub = PreparedDescriptors(p2.desc[uniq], p2.norm2[uniq], p2.unit)
        nearest_row, _, _, _ = _search_exact(sub, p1, MatchOptions(ratio=1.0, mutual=False,
                                                                    block_size=opts.block_size))
        return nearest_row[where] == rows
    c, r = found
    d = np.empty(len(c))
    kern.pair_d2(p1.desc, p2.desc, p1.norm2, p2.norm2, r, uniq[c], d)
    col_min = np.full(len(uniq), np.inf)
    np.minimum.at(col_min, c, d)
    # The row's own distance by the same kernel as its rivals', so that rounding treats them alike (every rival
    # closer than the row is among the pairs: its projected distance is below its exact one).
    own = np.empty(len(rows))
    kern.pair_d2(p1.desc, p2.desc, p1.norm2, p2.norm2, rows, cols, own)
    return own <= col_min[where]

