"""numba kernels of descriptor matching: one pass over each block of a distance product, and exact distances.

``scan_block`` reads a block of squared distances once and keeps for every row its k smallest values (ascending,
lowest column first among ties) and for every column its two smallest values. The numpy version needed five
passes over each 64 MiB block for less (argmin, fancy index, set inf, row min, column min), each from main
memory. ``rerank`` computes exact distances to a few candidate columns per row and decides the ratio test where
a lower bound on every other distance allows it; ``pairs_within`` and ``pair_d2`` serve the exact search of the
rows and columns it leaves open. Inputs are validated by ``raybundle.features.match``.
"""

import numba as nb
import numpy as np

# Decisions of ``rerank`` per row.
REJECT, ACCEPT, UNDECIDED = 0, 1, 2
# Larger than any squared distance of the package's descriptors: the "no value yet" of the running minima.
BIG = np.float32(3.0e38)
ZERO = np.float32(0.0)
# The most interleaved lanes of the per-row minimum pass (a multiple of the SIMD width).
_LANES = 256


@nb.njit(cache=True, nogil=True)
def _insert(vals, idx, v, j):
    """Put (v, j) among the k smallest (value, column) pairs held ascending in vals, idx (k,), if it belongs."""
    k = vals.shape[0]
    if v < vals[k - 1] or (v == vals[k - 1] and j < idx[k - 1]):
        p = k - 1
        while p > 0 and (vals[p - 1] > v or (vals[p - 1] == v and idx[p - 1] > j)):
            vals[p] = vals[p - 1]
            idx[p] = idx[p - 1]
            p -= 1
        vals[p] = v
        idx[p] = j


@nb.njit(cache=True, nogil=True)
def scan_block(G, pa2, pb2, top_val, top_idx, col_min1, col_min2, track_columns):
    """Update the row and column statistics with one block of distances, reading the block once.

    The block's values are v[r, j] = (G[r, j] + pb2[j]) + pa2[r] in float32, the same additions in the same order
    for rows and columns. G (R, M) float32; pa2 (R,), pb2 (M,) float32. top_val, top_idx (R, k) float32 / int64:
    per row of the block its k smallest values and their columns, ascending (ties: lower column first), filled
    here (BIG / −1 past M). col_min1, col_min2 (M,) float32: per column the smallest and second smallest value
    over the rows seen so far (equal for a tie); updated only if track_columns.

    Per row, one vectorised pass keeps the minimum of each of L interleaved lanes (columns t, t + L, ...) and
    updates the columns; the k-th smallest lane minimum τ bounds the row's k-th smallest value from above, so only
    the lanes whose minimum is at most τ (usually k of them) are searched element by element. Choosing τ costs
    ~L steps and the search ~k·M/L, hence L ≈ √(k·M), a multiple of 8 up to 256.
    """
    R, M = G.shape
    k = top_val.shape[1]
    L = min(_LANES, M, max(16, (int(np.sqrt(k * M)) + 7) // 8 * 8))
    S = M // L
    full = S * L
    # (S, L) views, so that every index below is a loop counter: numba then drops its negative-index handling and
    # LLVM vectorises the loops.
    pbr = pb2[:full].reshape(S, L)
    c1r = col_min1[:full].reshape(S, L)
    c2r = col_min2[:full].reshape(S, L)
    acc = np.empty(L, dtype=np.float32)
    sel = np.empty(k, dtype=np.float32)
    cap = 4 * k + 32
    buf_val = np.empty(cap, dtype=np.float32)
    buf_idx = np.empty(cap, dtype=np.int64)
    for r in range(R):
        gr = G[r, :full].reshape(S, L)
        a2 = pa2[r]
        for t in range(L):
            acc[t] = BIG
        for q in range(S):
            # "+ ZERO" makes each store unconditional: LLVM would otherwise turn a running minimum into a masked
            # store, which is slow on x86.
            if track_columns:
                for t in range(L):
                    v = gr[q, t] + pbr[q, t]
                    lane = acc[t]
                    acc[t] = (v if v < lane else lane) + ZERO
                    w = v + a2
                    m1 = c1r[q, t]
                    m2 = c2r[q, t]
                    hi = w if w > m1 else m1
                    c2r[q, t] = (hi if hi < m2 else m2) + ZERO
                    c1r[q, t] = (w if w < m1 else m1) + ZERO
            else:
                for t in range(L):
                    v = gr[q, t] + pbr[q, t]
                    lane = acc[t]
                    acc[t] = (v if v < lane else lane) + ZERO
        if full < M:  # the last, partial step, on views as well
            gt = G[r, full:]
            pt = pb2[full:]
            c1t = col_min1[full:]
            c2t = col_min2[full:]
            for t in range(M - full):
                v = gt[t] + pt[t]
                lane = acc[t]
                acc[t] = (v if v < lane else lane) + ZERO
                if track_columns:
                    w = v + a2
                    m1 = c1t[t]
                    m2 = c2t[t]
                    hi = w if w > m1 else m1
                    c2t[t] = (hi if hi < m2 else m2) + ZERO
                    c1t[t] = (w if w < m1 else m1) + ZERO
        # τ: the k-th smallest lane minimum (BIG when there are fewer than k lanes).
        for t in range(k):
            sel[t] = BIG
        for t in range(L):
            v = acc[t]
            if v < sel[k - 1]:
                p = k - 1
                while p > 0 and sel[p - 1] > v:
                    sel[p] = sel[p - 1]
                    p -= 1
                sel[p] = v
        tau = sel[k - 1]
        vals = top_val[r]
        idx = top_idx[r]
        for t in range(k):
            vals[t] = BIG
            idx[t] = -1
        # Every value ≤ τ of the lanes whose minimum is ≤ τ: the k smallest are among them, and comparing with τ
        # (a register) is cheap where inserting each element of those lanes was not (~a third of the kernel).
        # Usually k to 2k values qualify; more (many ties) go the element-by-element way.
        found = 0
        for t in range(L):
            if acc[t] > tau:
                continue
            for q in range(S):
                v = gr[q, t] + pbr[q, t]
                if v <= tau:
                    if found < cap:
                        buf_val[found] = v
                        buf_idx[found] = q * L + t
                    found += 1
            j = full + t
            if j < M:
                v = G[r, j] + pb2[j]
                if v <= tau:
                    if found < cap:
                        buf_val[found] = v
                        buf_idx[found] = j
                    found += 1
        if found <= cap:
            for c in range(found):
                _insert(vals, idx, buf_val[c], buf_idx[c])
        else:
            for t in range(L):
                if acc[t] > tau:
                    continue
                for q in range(S + 1):
                    j = q * L + t
                    if j >= M:
                        break
                    _insert(vals, idx, G[r, j] + pb2[j], j)
        for t in range(k):
            if idx[t] >= 0:
                vals[t] = vals[t] + a2


@nb.njit(cache=True, nogil=True)
def pairs_within(G, pq2, pt2, limit, max_pairs):
    """The pairs (q, t) with G[q, t] + pt2[t] <= limit[q] − pq2[q], in row order: G (Q, T), pq2 (Q,), pt2 (T,)
    float32, limit (Q,) -> (rows, cols, ok), rows and cols int64; ok False (and both empty) when more than
    max_pairs qualify."""
    Q, T = G.shape
    count = 0
    for q in range(Q):
        lim = limit[q] - pq2[q]
        g = G[q]
        for t in range(T):
            if g[t] + pt2[t] <= lim:
                count += 1
    if count > max_pairs:
        return np.empty(0, np.int64), np.empty(0, np.int64), False
    rows = np.empty(count, np.int64)
    cols = np.empty(count, np.int64)
    p = 0
    for q in range(Q):
        lim = limit[q] - pq2[q]
        g = G[q]
        for t in range(T):
            if g[t] + pt2[t] <= lim:
                rows[p] = q
                cols[p] = t
                p += 1
    return rows, cols, True


@nb.njit(cache=True, nogil=True, fastmath={"reassoc"})
def _d2(a, b, na2, nb2, i, j):
    """‖a_i − b_j‖² in float64 (the sum reassociated, so that it vectorises)."""
    s = 0.0
    x = a[i]
    y = b[j]
    for q in range(x.shape[0]):
        s += np.float64(x[q]) * np.float64(y[q])
    return na2[i] + nb2[j] - 2.0 * s


@nb.njit(cache=True, nogil=True)
def pair_d2(a, b, na2, nb2, rows, cols, out):
    """out[p] = ‖a[rows[p]] − b[cols[p]]‖² (float64) for P pairs."""
    for p in range(rows.shape[0]):
        out[p] = _d2(a, b, na2, nb2, rows[p], cols[p])


@nb.njit(cache=True, nogil=True)
def nearest_two(q, t, d, best, first_d2, second_d2, present):
    """Per query the nearest target and the two smallest distances, from pairs in query order.

    q (P,) int64 ascending, t (P,) int64 ascending within each query, d (P,) float64 their distances. Out, per
    query index that occurs in q: best (its nearest target; ties: lower target), first_d2, second_d2 (the second
    smallest distance, inf when the query has one pair) and present True; other queries are left as they are.
    """
    P = q.shape[0]
    p = 0
    while p < P:
        r = q[p]
        d1 = np.inf
        d2 = np.inf
        t1 = -1
        while p < P and q[p] == r:
            e = d[p]
            if e < d1:
                d2 = d1
                d1 = e
                t1 = t[p]
            elif e < d2:
                d2 = e
            p += 1
        best[r] = t1
        first_d2[r] = d1
        second_d2[r] = d2
        present[r] = True


@nb.njit(cache=True, nogil=True)
def rerank(a, b, na2, nb2, cand, bound, ratio2, use_ratio, eps, best_j, best_slot, best_d2, second_d2, decision):
    """Exact squared distances to each row's candidate columns, and the ratio test where it can be decided.

    a (N, D), b (M, D) float32; na2 (N,), nb2 (M,) float64 squared norms. cand (N, k) int64: candidate columns per
    row (−1: none). bound (N,) float32: a lower bound on the squared distance to every column that is not a
    candidate (less eps for rounding, here). Out, per row: best_j, best_slot, best_d2, second_d2 (the nearest
    candidate, its place in cand, its squared distance and the second smallest over the candidates; ties: lower
    column first) and decision: ACCEPT when the nearest candidate is the nearest column and passes
    d1 < ratio2 · d2 (with use_ratio; without it, when it is the nearest column); REJECT when no column can pass;
    UNDECIDED otherwise.
    """
    N = a.shape[0]
    k = cand.shape[1]
    for i in range(N):
        e1 = np.inf
        e2 = np.inf
        j1 = -1
        t1 = -1
        for t in range(k):
            j = cand[i, t]
            if j < 0:
                continue
            e = _d2(a, b, na2, nb2, i, j)
            if e < e1 or (e == e1 and j < j1):
                e2 = e1
                e1 = e
                j1 = j
                t1 = t
            elif e < e2:
                e2 = e
        L = np.float64(bound[i]) - eps
        best_j[i] = j1
        best_slot[i] = t1
        best_d2[i] = e1
        second_d2[i] = e2
        if use_ratio:
            # The true second distance lies in [min(e2, L), e2] once j1 is certainly nearest (e1 < L), and the
            # true nearest distance is at least min(e1, L).
            if e1 < ratio2 * min(e2, L):
                decision[i] = ACCEPT
            elif min(e1, L) >= ratio2 * (e2 + eps):
                decision[i] = REJECT
            else:
                decision[i] = UNDECIDED
        else:
            decision[i] = ACCEPT if e1 < L else UNDECIDED
