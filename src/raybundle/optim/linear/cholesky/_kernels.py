"""numba kernels of the block-sparse Cholesky factorisation: ordering, symbolic analysis, numeric factor, solve.

Ordering: minimum external degree on the elimination graph of the block graph, each block weighted by its
size, with supervariables and mass elimination (George & Liu 1989). Symbolic: elimination tree with path
compression and column structures from row subtrees (Liu 1986, 1990), postorder, fundamental supernodes
relaxed by amalgamation (Ashcraft & Grimes 1989). Numeric: left-looking supernodal Cholesky with linked lists
of pending descendants (Ng & Peyton 1993; CHOLMOD's super_numeric, Chen et al. 2008), each supernode a dense
row-major panel whose large products go to BLAS."""

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _merge_clique(nbrs, u, eliminated, clique, weight, mark, stamp):
    """nbrs[u] ← (nbrs[u] \\ {eliminated}) ∪ (clique \\ {u}); returns (its weight, the sum of its ids as a hash)."""
    old = nbrs[u]
    buf = np.empty(old.shape[0] + clique.shape[0], dtype=np.int64)
    k = 0
    total = 0
    key = u
    mark[u] = stamp
    for src in (old, clique):
        for x in src:
            if x != eliminated and mark[x] != stamp:
                buf[k] = x
                k += 1
                mark[x] = stamp
                total += weight[x]
                key += x
    nbrs[u] = buf[:k]
    return total, key


@nb.njit(cache=True)
def _covered(nodes, skip, mark, stamp):
    """Whether every entry of nodes other than skip carries the mark stamp."""
    for x in nodes:
        if x != skip and mark[x] != stamp:
            return False
    return True


@nb.njit(cache=True)
def _absorb(nbrs, u1, u2, alive, wt, deg, member_next, member_last):
    """Merge node u2 into the supervariable u1 (their closed neighbourhoods are equal) and drop it from the graph."""
    alive[u2] = False
    wt[u1] += wt[u2]
    deg[u1] -= wt[u2]  # every other node saw both u1 and u2, so its degree stands
    member_next[member_last[u1]] = u2
    member_last[u1] = member_last[u2]
    for x in nbrs[u2]:
        lst = nbrs[x]
        k = 0
        for y in lst:
            if y != u2:
                lst[k] = y
                k += 1
        nbrs[x] = lst[:k]


@nb.njit(cache=True)
def minimum_degree(xadj, adj, weight):
    """Minimum-degree order of a graph (CSR xadj (B+1,), adj, no self loops) with node weights weight (B,).

    Exact external degrees on the elimination graph, with indistinguishable nodes merged into supervariables
    and eliminated together (mass elimination; George & Liu 1989, "The evolution of the minimum degree ordering
    algorithm"). Eliminating a node joins its neighbours into a clique; the next is the supervariable whose
    neighbours weigh least. Once the rest is one clique every order fills alike, so it follows in index order.
    Returns order (B,): order[k] is the node eliminated k-th.
    """
    nnode = xadj.shape[0] - 1
    nbrs = [adj[xadj[v]:xadj[v + 1]].copy() for v in range(nnode)]
    wt = weight.astype(np.int64)
    deg = np.zeros(nnode, dtype=np.int64)
    for v in range(nnode):
        for u in nbrs[v]:
            deg[v] += wt[u]
    alive = np.ones(nnode, dtype=np.bool_)
    member_next = np.full(nnode, -1, dtype=np.int64)  # the nodes of each supervariable, as a linked list
    member_last = np.arange(nnode)
    mark = np.zeros(nnode, dtype=np.int64)
    stamp = 0
    key = np.zeros(nnode, dtype=np.int64)
    bucket_head = np.full(nnode, -1, dtype=np.int64)
    bucket_next = np.full(nnode, -1, dtype=np.int64)
    order = np.empty(nnode, dtype=np.int64)
    step = 0
    remaining = nnode
    while remaining > 0:
        best = -1
        min_count = nnode
        for v in range(nnode):
            if alive[v]:
                if best < 0 or deg[v] < deg[best]:
                    best = v
                min_count = min(min_count, nbrs[v].shape[0])
        done = min_count == remaining - 1
        for v in range(nnode) if done else range(best, best + 1):
            if alive[v]:
                m = v
                while m != -1:
                    order[step] = m
                    step += 1
                    m = member_next[m]
        if done:
            break
        alive[best] = False
        remaining -= 1
        clique = nbrs[best]
        for u in clique:
            stamp += 1
            deg[u], key[u] = _merge_clique(nbrs, u, best, clique, wt, mark, stamp)
        # Clique members with equal closed neighbourhoods become one supervariable. Equal neighbourhoods have
        # equal keys, so only members in the same key bucket (a chain through bucket_head/bucket_next) compare.
        for u in clique:
            h = key[u] % nnode
            bucket_next[u] = bucket_head[h]
            bucket_head[h] = u
        for u1 in clique:
            h = key[u1] % nnode
            if bucket_head[h] == -1:
                continue
            if alive[u1]:
                stamp += 1
                mark[u1] = stamp
                for x in nbrs[u1]:
                    mark[x] = stamp
                u2 = bucket_head[h]
                while u2 != -1:
                    if u2 != u1 and alive[u2] and key[u2] == key[u1] and mark[u2] == stamp \
                            and nbrs[u2].shape[0] == nbrs[u1].shape[0] and _covered(nbrs[u2], u1, mark, stamp):
                        _absorb(nbrs, u1, u2, alive, wt, deg, member_next, member_last)
                        remaining -= 1
                    u2 = bucket_next[u2]
        for u in clique:
            bucket_head[key[u] % nnode] = -1
    return order


@nb.njit(cache=True)
def elimination_tree(xadj, adj, iperm):
    """Parent (B,) of each node in the elimination tree of the graph permuted by iperm (old → new); −1: root."""
    nnode = xadj.shape[0] - 1
    perm = np.empty(nnode, dtype=np.int64)
    for v in range(nnode):
        perm[iperm[v]] = v
    parent = np.full(nnode, -1, dtype=np.int64)
    ancestor = np.full(nnode, -1, dtype=np.int64)
    for k in range(nnode):
        v = perm[k]
        for t in range(xadj[v], xadj[v + 1]):
            i = iperm[adj[t]]
            # Climb from i to the root of its current subtree, compressing the path onto k.
            while i != -1 and i < k:
                nxt = ancestor[i]
                ancestor[i] = k
                if nxt == -1:
                    parent[i] = k
                i = nxt
    return parent


@nb.njit(cache=True)
def postorder(parent):
    """Depth-first postorder (B,) of a forest given by parent (−1: root); children visited in increasing order."""
    nnode = parent.shape[0]
    head = np.full(nnode, -1, dtype=np.int64)
    nxt = np.full(nnode, -1, dtype=np.int64)
    for v in range(nnode - 1, -1, -1):
        p = parent[v]
        if p >= 0:
            nxt[v] = head[p]
            head[p] = v
    post = np.empty(nnode, dtype=np.int64)
    stack = np.empty(nnode, dtype=np.int64)
    k = 0
    for root in range(nnode):
        if parent[root] != -1:
            continue
        top = 0
        stack[0] = root
        while top >= 0:
            v = stack[top]
            c = head[v]
            if c == -1:
                top -= 1
                post[k] = v
                k += 1
            else:
                head[v] = nxt[c]
                top += 1
                stack[top] = c
    return post


@nb.njit(cache=True)
def column_structure(xadj, adj, iperm, parent, width, max_flops):
    """Block rows below the diagonal of each column of L (permuted numbering) and the factor's cost.

    Row i of L holds the columns of the row subtree of i: the etree paths from each k < i with A_ik ≠ 0 up to
    i (Liu 1986). Walking rows in order appends each column's rows already sorted. width (B,): block sizes in
    permuted order. Returns (ptr (B+1,), rows: CSR structures, nnz: scalar nonzeros of L with its diagonal,
    flops: Σ over scalar columns of count², complete). The analysis stops (complete False, empty structures)
    once flops pass max_flops, so a poor order costs little to reject.
    """
    nnode = xadj.shape[0] - 1
    perm = np.empty(nnode, dtype=np.int64)
    for v in range(nnode):
        perm[iperm[v]] = v
    count = np.zeros(nnode, dtype=np.int64)
    below = np.zeros(nnode, dtype=np.int64)  # scalar rows below the diagonal block so far
    mark = np.full(nnode, -1, dtype=np.int64)
    flops = 0.0
    for j in range(nnode):
        w = float(width[j])
        flops += w * (w + 1.0) * (2.0 * w + 1.0) / 6.0
    for i in range(nnode):
        mark[i] = i
        wi = float(width[i])
        v = perm[i]
        for t in range(xadj[v], xadj[v + 1]):
            j = iperm[adj[t]]
            while j < i and mark[j] != i:
                mark[j] = i
                wj = float(width[j])
                # Each of column j's wj scalar columns grows by wi rows: Σ_c (a_c + wi)² − a_c².
                flops += 2.0 * wi * (wj * (wj + 1.0) / 2.0 + wj * below[j]) + wj * wi * wi
                below[j] += width[i]
                count[j] += 1
                j = parent[j]
        if flops > max_flops:
            return np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64), 0, flops, False
    nnz = 0
    ptr = np.zeros(nnode + 1, dtype=np.int64)
    for j in range(nnode):
        nnz += width[j] * (width[j] + 1) // 2 + width[j] * below[j]
        ptr[j + 1] = ptr[j] + count[j]
    rows = np.empty(ptr[nnode], dtype=np.int64)
    fill = ptr[:nnode].copy()
    mark[:] = -1
    for i in range(nnode):
        mark[i] = i
        v = perm[i]
        for t in range(xadj[v], xadj[v + 1]):
            j = iperm[adj[t]]
            while j < i and mark[j] != i:
                mark[j] = i
                rows[fill[j]] = i
                fill[j] += 1
                j = parent[j]
    return ptr, rows, nnz, flops, True


@nb.njit(cache=True)
def workspace_size(row_ptr, row, col_start, snode_of_col):
    """Largest product m × k that one supernode's update of another needs (see ``factorize``)."""
    size = 0
    for s in range(col_start.shape[0] - 1):
        nr = row_ptr[s + 1] - row_ptr[s]
        p = col_start[s + 1] - col_start[s]
        while p < nr:
            target = snode_of_col[row[row_ptr[s] + p]]
            q = p
            while q < nr and row[row_ptr[s] + q] < col_start[target + 1]:
                q += 1
            size = max(size, (nr - p) * (q - p))
            p = q
    return size


@nb.njit(cache=True)
def _accept(width, zeros, entries, relax_width, relax_zeros):
    """Whether a merged supernode of ``width`` scalar columns with ``zeros`` of ``entries`` stored values is kept."""
    frac = zeros / entries
    for t in range(relax_width.shape[0]):
        if width <= relax_width[t]:
            return frac <= relax_zeros[t]
    return frac <= relax_zeros[relax_zeros.shape[0] - 1]


@nb.njit(cache=True)
def amalgamate(parent, ptr, rows, width, relax_width, relax_zeros):
    """Group consecutive block columns into supernodes; returns their first blocks (S+1,), ending with B.

    A column j merges into the supernode of j + 1 when j + 1 is its parent and the merge stores few explicit
    zeros (relax_width (T,): ascending scalar widths; relax_zeros (T+1,): the fraction of zeros allowed up to
    each width, and beyond the last).
    A merge without new zeros (a fundamental supernode) is always taken.
    """
    nblk = parent.shape[0]
    below = np.zeros(nblk, dtype=np.int64)
    for j in range(nblk):
        for t in range(ptr[j], ptr[j + 1]):
            below[j] += width[rows[t]]
    top = np.arange(nblk)  # the last block of each column's supernode: its below rows are the supernode's
    group_width = width.copy()
    group_zeros = np.zeros(nblk, dtype=np.int64)
    for j in range(nblk - 2, -1, -1):
        if parent[j] != j + 1:
            continue
        g = top[j + 1]
        extra = width[j] * (group_width[g] + below[g] - below[j])
        new_width = group_width[g] + width[j]
        new_zeros = group_zeros[g] + extra
        entries = new_width * (new_width + 1) // 2 + new_width * below[g]
        if extra == 0 or _accept(new_width, float(new_zeros), float(entries), relax_width, relax_zeros):
            top[j] = g
            group_width[g] = new_width
            group_zeros[g] = new_zeros
    count = 1
    for j in range(1, nblk):
        if top[j] != top[j - 1]:
            count += 1
    first = np.empty(count + 1, dtype=np.int64)
    k = 0
    for j in range(nblk):
        if j == 0 or top[j] != top[j - 1]:
            first[k] = j
            k += 1
    first[count] = nblk
    return first


@nb.njit(cache=True)
def supernode_layout(first, ptr, rows, width, offset):
    """Row lists and panel offsets of the supernodes (all in permuted numbering).

    first (S+1,): first block of each supernode; ptr, rows: block column structures; width (B,), offset (B,):
    size and scalar offset of each block. Returns block rows (brow_ptr (S+1,), brow: the supernode's own blocks
    then the blocks below the last one, ascending), their local scalar row starts (brow_start), scalar rows
    (row_ptr (S+1,), row), panel offsets val_ptr (S+1,) of the (rows × width) row-major panels, the first
    scalar column of each supernode col_start (S+1,) and the supernode of each block (B,).
    """
    nsup = first.shape[0] - 1
    nblk = width.shape[0]
    brow_ptr = np.zeros(nsup + 1, dtype=np.int64)
    row_ptr = np.zeros(nsup + 1, dtype=np.int64)
    val_ptr = np.zeros(nsup + 1, dtype=np.int64)
    snode_of = np.empty(nblk, dtype=np.int64)
    col_start = np.zeros(nsup + 1, dtype=np.int64)
    for s in range(nsup):
        b0, b1 = first[s], first[s + 1]
        last = b1 - 1
        w = offset[last] + width[last] - offset[b0]
        col_start[s] = offset[b0]
        col_start[s + 1] = offset[b0] + w
        nrows = w
        for t in range(ptr[last], ptr[last + 1]):
            nrows += width[rows[t]]
        brow_ptr[s + 1] = brow_ptr[s] + (b1 - b0) + ptr[last + 1] - ptr[last]
        row_ptr[s + 1] = row_ptr[s] + nrows
        val_ptr[s + 1] = val_ptr[s] + nrows * w
        snode_of[b0:b1] = s
    brow = np.empty(brow_ptr[nsup], dtype=np.int64)
    brow_start = np.empty(brow_ptr[nsup], dtype=np.int64)
    row = np.empty(row_ptr[nsup], dtype=np.int64)
    for s in range(nsup):
        b0, b1 = first[s], first[s + 1]
        last = b1 - 1
        k = brow_ptr[s]
        r = 0
        for b in range(b0, b1):
            brow[k] = b
            k += 1
        for t in range(ptr[last], ptr[last + 1]):
            brow[k] = rows[t]
            k += 1
        for t in range(brow_ptr[s], brow_ptr[s + 1]):
            b = brow[t]
            brow_start[t] = r
            for i in range(width[b]):
                row[row_ptr[s] + r] = offset[b] + i
                r += 1
    return brow_ptr, brow, brow_start, row_ptr, row, val_ptr, col_start, snode_of


@nb.njit(cache=True)
def assembly_map(row_ptr, col, iperm, snode_of, col_start, offset, brow_ptr, brow, brow_start, val_ptr):
    """Where each block S_ab of the upper pattern (row_ptr (B+1,), col (K,)) lands in the factor's storage.

    Returns dst (K,): the storage index of the block's (0, 0) entry, stride (K,): the panel's row length, and
    trans (K,): whether S_ab is stored transposed (when b precedes a in the elimination order).
    """
    nnz = col.shape[0]
    dst = np.empty(nnz, dtype=np.int64)
    stride = np.empty(nnz, dtype=np.int64)
    trans = np.zeros(nnz, dtype=np.bool_)
    for a in range(row_ptr.shape[0] - 1):
        for t in range(row_ptr[a], row_ptr[a + 1]):
            pa, pb = iperm[a], iperm[col[t]]
            r, c = pa, pb
            if pa < pb:
                r, c = pb, pa
                trans[t] = True
            s = snode_of[c]
            w = col_start[s + 1] - col_start[s]
            lo, hi = brow_ptr[s], brow_ptr[s + 1] - 1
            while lo < hi:  # the block row r of the supernode, by bisection
                mid = (lo + hi) >> 1
                if brow[mid] < r:
                    lo = mid + 1
                else:
                    hi = mid
            dst[t] = val_ptr[s] + brow_start[lo] * w + offset[c] - col_start[s]
            stride[t] = w
    return dst, stride, trans


@nb.njit(cache=True)
def scatter(data, row_ptr, col, slot, bsize, dst, stride, trans, lx):
    """Copy the blocks of S from their storage ``data`` into the zeroed factor storage ``lx``."""
    for a in range(row_ptr.shape[0] - 1):
        na = bsize[a]
        for t in range(row_ptr[a], row_ptr[a + 1]):
            nbk = bsize[col[t]]
            s0, d0, ld = slot[t], dst[t], stride[t]
            if trans[t]:
                for i in range(na):
                    for j in range(nbk):
                        lx[d0 + j * ld + i] = data[s0 + i * nbk + j]
            else:
                for i in range(na):
                    for j in range(nbk):
                        lx[d0 + i * ld + j] = data[s0 + i * nbk + j]


# Products with fewer multiply-adds than this run as plain loops; BLAS's call overhead wins above it.
_BLAS_MIN_WORK = 2048
# Column chunk of the blocked panel factorisation: a chunk is factorised by loops, the rest updated by BLAS.
# Narrow chunks keep most work in BLAS; wide panels take wider chunks, for fewer and squarer BLAS products.
_PANEL_CHUNK = 16
_WIDE_PANEL = 256
_WIDE_CHUNK = 64


@nb.njit(cache=True, fastmath={"reassoc", "contract"})
def _update_loops(pk, p, q, rows_k, rel, pj, c0):
    """pj[rel[i], rows_k[p + j] − c0] −= pk[p + i] · pk[p + j] for p ≤ j < q, j ≤ i (lower part only)."""
    m = pk.shape[0] - p
    k = q - p
    wk = pk.shape[1]
    for i in range(m):
        ri = rel[i]
        for j in range(min(i + 1, k)):
            acc = 0.0
            for t in range(wk):
                acc += pk[p + i, t] * pk[p + j, t]
            pj[ri, rows_k[p + j] - c0] -= acc


@nb.njit(cache=True)
def _gemm_nt(a, b, out):
    """out (m, k) = a (m, t) · b (k, t)ᵀ by BLAS; every product goes through here, so np.dot compiles once."""
    np.dot(a, b.T, out)


@nb.njit(cache=True)
def _update_blas(pk, p, q, rows_k, rel, pj, c0, work):
    """As _update_loops, with the product formed by BLAS into ``work``."""
    m = pk.shape[0] - p
    k = q - p
    prod = work[:m * k].reshape(m, k)
    _gemm_nt(pk[p:], pk[p:q], prod)
    for i in range(m):
        ri = rel[i]
        for j in range(min(i + 1, k)):
            pj[ri, rows_k[p + j] - c0] -= prod[i, j]


@nb.njit(cache=True, fastmath={"reassoc", "contract"})
def _chunk_loops(panel, k0, k1):
    """Factorise columns k0..k1 of a panel already updated by columns < k0; False on a non-positive pivot.

    The (k1−k0)² diagonal block first, then the rows below solve against it four at a time, sharing each
    load of the diagonal block.
    """
    nrows = panel.shape[0]
    for j in range(k0, k1):
        d = panel[j, j]
        for t in range(k0, j):
            d -= panel[j, t] * panel[j, t]
        if not d > 0.0:  # also catches NaN
            return False
        d = np.sqrt(d)
        panel[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, k1):
            acc = panel[i, j]
            for t in range(k0, j):
                acc -= panel[i, t] * panel[j, t]
            panel[i, j] = acc * inv
    i = k1
    while i + 4 <= nrows:
        for j in range(k0, k1):
            a0, a1, a2, a3 = panel[i, j], panel[i + 1, j], panel[i + 2, j], panel[i + 3, j]
            for t in range(k0, j):
                ljt = panel[j, t]
                a0 -= panel[i, t] * ljt
                a1 -= panel[i + 1, t] * ljt
                a2 -= panel[i + 2, t] * ljt
                a3 -= panel[i + 3, t] * ljt
            inv = 1.0 / panel[j, j]
            panel[i, j], panel[i + 1, j], panel[i + 2, j], panel[i + 3, j] = a0 * inv, a1 * inv, a2 * inv, a3 * inv
        i += 4
    while i < nrows:
        for j in range(k0, k1):
            acc = panel[i, j]
            for t in range(k0, j):
                acc -= panel[i, t] * panel[j, t]
            panel[i, j] = acc / panel[j, j]
        i += 1
    return True


@nb.njit(cache=True)
def panel_cholesky(panel, work):
    """Cholesky of a supernode's (rows, w) panel in place: L_d·L_dᵀ of its top (w, w) block, then L_b = A_b·L_d⁻ᵀ.

    Reads only the lower triangle of the top block and clears its strict upper triangle. Returns False if a
    pivot is not positive (the block is not positive definite).
    """
    nrows, w = panel.shape
    chunk = _PANEL_CHUNK if w <= _WIDE_PANEL else _WIDE_CHUNK
    for k0 in range(0, w, chunk):
        k1 = min(w, k0 + chunk)
        if k0 > 0:
            # Left-looking within the panel: columns k0..k1 take the updates of all columns before k0.
            m, k = nrows - k0, k1 - k0
            left = np.empty((m, k0))
            for i in range(m):
                for t in range(k0):
                    left[i, t] = panel[k0 + i, t]
            prod = work[:m * k].reshape(m, k)
            _gemm_nt(left, left[:k], prod)
            for i in range(m):
                for j in range(k):
                    panel[k0 + i, k0 + j] -= prod[i, j]
        if not _chunk_loops(panel, k0, k1):
            return False
    for i in range(w):
        for j in range(i + 1, w):
            panel[i, j] = 0.0
    return True


@nb.njit(cache=True)
def factorize(lx, row_ptr, row, val_ptr, col_start, snode_of_col, work):
    """Left-looking supernodal Cholesky of the assembled factor storage ``lx`` in place; False if not SPD.

    Supernode s owns scalar columns col_start[s]..col_start[s+1] and the panel lx[val_ptr[s]:val_ptr[s+1]] of
    shape (row_ptr[s+1] − row_ptr[s], width), its rows row[row_ptr[s]:row_ptr[s+1]] ascending. Each finished
    supernode waits in the list of the next supernode its rows reach (Ng & Peyton 1993), so supernode j is
    updated exactly by the descendants whose rows meet its columns.
    """
    nsup = col_start.shape[0] - 1
    n = col_start[nsup]
    local = np.empty(n, dtype=np.int64)
    head = np.full(nsup, -1, dtype=np.int64)
    link = np.full(nsup, -1, dtype=np.int64)
    pos = np.zeros(nsup, dtype=np.int64)
    rel = np.empty(n, dtype=np.int64)
    for j in range(nsup):
        c0, c1 = col_start[j], col_start[j + 1]
        wj = c1 - c0
        nrj = row_ptr[j + 1] - row_ptr[j]
        for t in range(nrj):
            local[row[row_ptr[j] + t]] = t
        pj = lx[val_ptr[j]:val_ptr[j + 1]].reshape(nrj, wj)
        k = head[j]
        while k != -1:
            k_next = link[k]
            wk = col_start[k + 1] - col_start[k]
            nrk = row_ptr[k + 1] - row_ptr[k]
            rows_k = row[row_ptr[k]:row_ptr[k + 1]]
            pk = lx[val_ptr[k]:val_ptr[k + 1]].reshape(nrk, wk)
            p = pos[k]
            q = p
            while q < nrk and rows_k[q] < c1:
                q += 1
            m = nrk - p
            for i in range(m):
                rel[i] = local[rows_k[p + i]]
            if m * (q - p) * wk < _BLAS_MIN_WORK:
                _update_loops(pk, p, q, rows_k, rel, pj, c0)
            else:
                _update_blas(pk, p, q, rows_k, rel, pj, c0, work)
            pos[k] = q
            if q < nrk:
                nxt = snode_of_col[rows_k[q]]
                link[k] = head[nxt]
                head[nxt] = k
            k = k_next
        if not panel_cholesky(pj, work):
            return False
        if nrj > wj:
            nxt = snode_of_col[row[row_ptr[j] + wj]]
            pos[j] = wj
            link[j] = head[nxt]
            head[nxt] = j
    return True


@nb.njit(cache=True, fastmath={"reassoc", "contract"})
def solve(lx, row_ptr, row, val_ptr, col_start, y):
    """Solve L·Lᵀ·x = y in place (y (n,) in the factor's permuted order) with the supernodal factor.

    Each supernode: a triangular solve with its (w, w) diagonal block, then the rows below, each a dot product
    (forward) or an axpy (backward) along a contiguous panel row.
    """
    nsup = col_start.shape[0] - 1
    for s in range(nsup):
        c0, c1 = col_start[s], col_start[s + 1]
        w = c1 - c0
        nr = row_ptr[s + 1] - row_ptr[s]
        panel = lx[val_ptr[s]:val_ptr[s + 1]].reshape(nr, w)
        for i in range(w):
            acc = y[c0 + i]
            for t in range(i):
                acc -= panel[i, t] * y[c0 + t]
            y[c0 + i] = acc / panel[i, i]
        xs = y[c0:c1]
        for i in range(w, nr):
            acc = 0.0
            for t in range(w):
                acc += panel[i, t] * xs[t]
            y[row[row_ptr[s] + i]] -= acc
    for s in range(nsup - 1, -1, -1):
        c0, c1 = col_start[s], col_start[s + 1]
        w = c1 - c0
        nr = row_ptr[s + 1] - row_ptr[s]
        panel = lx[val_ptr[s]:val_ptr[s + 1]].reshape(nr, w)
        xs = y[c0:c1]
        for i in range(w, nr):
            yi = y[row[row_ptr[s] + i]]
            for t in range(w):
                xs[t] -= panel[i, t] * yi
        for i in range(w - 1, -1, -1):
            acc = xs[i]
            for t in range(i + 1, w):
                acc -= panel[t, i] * xs[t]
            xs[i] = acc / panel[i, i]
