"""numba kernels of block RANSAC (``raybundle.robust._batch``): drawing minimal samples, stacking the solvers'
solutions and picking the block's lowest MSAC cost.

Each replaces a handful of numpy calls whose fixed cost (~10 µs each) was paid thousands of times a pair: on 300
lego pairs the argsort that drew the samples, the masks that stacked the solutions and the reductions that
scored them took a third of the verification time, more than the 7-point solver. They compute what those calls
computed, with the same ties, so that RANSAC draws the same samples and keeps the same models.
"""

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def smallest_keys(keys, size, out):
    """Per row of keys (B, N), the columns of its ``size`` smallest keys in ascending order of key (the first
    column among equal keys): out (B, size), what ``np.argsort(keys, axis=1, kind="stable")[:, :size]`` holds.

    One pass over the row keeps the ``size`` smallest so far in order (size ≤ N): a key enters only when it is
    below the largest kept, which after the first few columns is rare, and it goes after every kept key not above
    it, so that equal keys keep their column order."""
    B, N = keys.shape
    kept = np.empty(size)
    for b in range(B):
        row = keys[b]
        n = 0
        for j in range(N):
            v = row[j]
            if n == size and not v < kept[size - 1]:
                continue
            q = n if n < size else size - 1  # the slot it ends in, moved down past larger keys
            while q > 0 and kept[q - 1] > v:
                kept[q] = kept[q - 1]
                out[b, q] = out[b, q - 1]
                q -= 1
            kept[q] = v
            out[b, q] = j
            if n < size:
                n += 1


@nb.njit(cache=True)
def rows_with_repeats(samples):
    """The rows of samples (B, s) that hold some index twice, ascending: (R,) int64, what
    ``np.flatnonzero(np.any(np.diff(np.sort(samples, axis=1), axis=1) == 0, axis=1))`` gives, by s²/2 comparisons a
    row rather than a sort."""
    B, size = samples.shape
    flags = np.zeros(B, dtype=np.bool_)
    count = 0
    for b in range(B):
        for i in range(1, size):
            for j in range(i):
                if samples[b, i] == samples[b, j]:
                    flags[b] = True
        count += flags[b]
    rows = np.empty(count, dtype=np.int64)
    k = 0
    for b in range(B):
        if flags[b]:
            rows[k] = b
            k += 1
    return rows


@nb.njit(cache=True)
def stack_solutions(out, counts):
    """Solutions out[s, :counts[s]] of S samples (S, K, 3, 3) stacked sample by sample, without any that has a
    non-finite entry: (models (M, 3, 3), owner (M,) the sample of each)."""
    S, K = out.shape[0], out.shape[1]
    keep = np.zeros((S, K), dtype=np.bool_)
    total = 0
    for s in range(S):
        for k in range(min(counts[s], K)):
            finite = True
            for i in range(3):
                for j in range(3):
                    if not math.isfinite(out[s, k, i, j]):
                        finite = False
            keep[s, k] = finite
            total += finite
    models = np.empty((total, 3, 3))
    owner = np.empty(total, dtype=np.intp)
    m = 0
    for s in range(S):
        for k in range(K):
            if keep[s, k]:
                # Element by element: a slice assignment between arrays compiles into numba's general
                # broadcasting code, which took ten times this kernel's other compile time.
                for i in range(3):
                    for j in range(3):
                        models[m, i, j] = out[s, k, i, j]
                owner[m] = s
                m += 1
    return models, owner


@nb.njit(cache=True)
def lowest_msac_cost(sq, threshold_sq):
    """The row of sq (M, N) with the lowest MSAC cost Σ min(e², t²) and that cost: (row, cost); the first row among
    equal costs. NaN costs t², like any outlier (numpy's fmin)."""
    best = -1
    best_cost = math.inf
    for m in range(sq.shape[0]):
        cost = 0.0
        for i in range(sq.shape[1]):
            v = sq[m, i]
            cost += v if v < threshold_sq else threshold_sq
        if best < 0 or cost < best_cost:
            best, best_cost = m, cost
    return best, best_cost
