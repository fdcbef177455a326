"""numba kernels of the block-sparse Cholesky factorisation: ordering, symbolic analysis, numeric factor, solve.

Ordering: exact minimum degree on the elimination graph of the block graph, each block weighted by its size
(Rose 1972; George & Liu 1989, §5). Symbolic: elimination tree with path compression (Liu 1986), postorder,
column structures as unions of children structures, fundamental supernodes relaxed by amalgamation (Ashcraft &
Grimes 1989). Numeric: left-looking supernodal Cholesky with linked lists of pending descendants (Ng & Peyton
1993; CHOLMOD's super_numeric, Chen et al. 2008), each supernode a dense row-major panel.
"""

import numba as nb
import numpy as np


@nb.njit(cache=True)
def minimum_degree(xadj, adj, weight):
    """Exact minimum-degree order of a graph (CSR xadj (B+1,), adj, no self loops), degrees weighted by weight (B,).

    Eliminating a node joins its neighbours into a clique; the next node is the one whose neighbours weigh least.
    Once the remaining nodes form a clique every order gives the same fill, so they follow in index order.
    Returns order (B,): order[k] is the node eliminated k-th.
    """
    nnode = xadj.shape[0] - 1
    nbrs = [adj[xadj[v]:xadj[v + 1]].copy() for v in range(nnode)]
    deg = np.zeros(nnode, dtype=np.int64)
    for v in range(nnode):
        for u in nbrs[v]:
            deg[v] += weight[u]
    alive = np.ones(nnode, dtype=np.bool_)
    mark = np.zeros(nnode, dtype=np.int64)
    stamp = 0
    order = np.empty(nnode, dtype=np.int64)
    step = 0
    while step < nnode:
        best = -1
        min_count = nnode
        for v in range(nnode):
            if alive[v]:
                if best < 0 or deg[v] < deg[best]:
                    best = v
                if nbrs[v].shape[0] < min_count:
                    min_count = nbrs[v].shape[0]
        if min_count == nnode - step - 1:
            for v in range(nnode):
                if alive[v]:
                    order[step] = v
                    step += 1
            break
        order[step] = best
        step += 1
        alive[best] = False
        clique = nbrs[best]
        for u in clique:
            stamp += 1
            old = nbrs[u]
            buf = np.empty(old.shape[0] + clique.shape[0], dtype=np.int64)
            k = 0
            d = 0
            mark[u] = stamp
            for x in old:
                if x != best:
                    buf[k] = x
                    k += 1
                    mark[x] = stamp
                    d += weight[x]
            for x in clique:
                if mark[x] != stamp:
                    buf[k] = x
                    k += 1
                    mark[x] = stamp
                    d += weight[x]
            nbrs[u] = buf[:k]
            deg[u] = d
    return order


@nb.njit(cache=True)
def elimination_tree(xadj, adj, iperm):
    """Parent (B,) of each node in the elimination tree of the graph permuted by iperm (old → new); −1: root."""
    nnode = xadj.shape[0] - 1
    perm = np.empty(nnode, dtype=np.int64)
    perm[iperm] = np.arange(nnode)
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
def column_structure(xadj, adj, iperm, parent):
    """Block rows below the diagonal of each column of L (permuted numbering): CSR (ptr (B+1,), rows), sorted.

    struct(j) = {i > j : A_ij ≠ 0} ∪ ⋃ over children c of struct(c) \\ {j}; a child precedes its parent.
    """
    nnode = xadj.shape[0] - 1
    perm = np.empty(nnode, dtype=np.int64)
    perm[iperm] = np.arange(nnode)
    head = np.full(nnode, -1, dtype=np.int64)
    nxt = np.full(nnode, -1, dtype=np.int64)
    for v in range(nnode - 1, -1, -1):
        p = parent[v]
        if p >= 0:
            nxt[v] = head[p]
            head[p] = v
    mark = np.full(nnode, -1, dtype=np.int64)
    cols = []
    count = 0
    buf = np.empty(nnode, dtype=np.int64)
    for j in range(nnode):
        k = 0
        mark[j] = j
        v = perm[j]
        for t in range(xadj[v], xadj[v + 1]):
            i = iperm[adj[t]]
            if i > j and mark[i] != j:
                mark[i] = j
                buf[k] = i
                k += 1
        c = head[j]
        while c != -1:
            for i in cols[c]:
                if mark[i] != j:
                    mark[i] = j
                    buf[k] = i
                    k += 1
            c = nxt[c]
        cols.append(np.sort(buf[:k]))
        count += k
    ptr = np.zeros(nnode + 1, dtype=np.int64)
    rows = np.empty(count, dtype=np.int64)
    for j in range(nnode):
        ptr[j + 1] = ptr[j] + cols[j].shape[0]
        rows[ptr[j]:ptr[j + 1]] = cols[j]
    return ptr, rows


@nb.njit(cache=True)
def factor_cost(ptr, rows, width):
    """Scalar nonzeros of L (diagonal included) and Cholesky flops Σ_col count², for block column structures."""
    nnz = 0
    flops = 0.0
    for j in range(ptr.shape[0] - 1):
        below = 0
        for t in range(ptr[j], ptr[j + 1]):
            below += width[rows[t]]
        w = width[j]
        nnz += w * (w + 1) // 2 + w * below
        for c in range(w):
            count = w - c + below
            flops += float(count) * float(count)
    return nnz, flops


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
    zeros (relax_width (T,) ascending scalar widths, relax_zeros (T,) the zero fraction allowed up to each).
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
    (row_ptr (S+1,), row), panel offsets val_ptr (S+1,) of the (rows × width) row-major panels, and the
    supernode of each block (B,).
    """
    nsup = first.shape[0] - 1
    nblk = width.shape[0]
    brow_ptr = np.zeros(nsup + 1, dtype=np.int64)
    row_ptr = np.zeros(nsup + 1, dtype=np.int64)
    val_ptr = np.zeros(nsup + 1, dtype=np.int64)
    snode_of = np.empty(nblk, dtype=np.int64)
    for s in range(nsup):
        b0, b1 = first[s], first[s + 1]
        last = b1 - 1
        w = offset[last] + width[last] - offset[b0]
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
    return brow_ptr, brow, brow_start, row_ptr, row, val_ptr, snode_of


@nb.njit(cache=True)
def assembly_map(row_ptr, col, bsize, iperm, snode_of, first, offset, brow_ptr, brow, brow_start, val_ptr):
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
            w = offset[first[s + 1] - 1] + bsize_at(first[s + 1] - 1, bsize, iperm) - offset[first[s]]
            lo, hi = brow_ptr[s], brow_ptr[s + 1] - 1
            while lo < hi:  # the block row r of the supernode, by bisection
                mid = (lo + hi) >> 1
                if brow[mid] < r:
                    lo = mid + 1
                else:
                    hi = mid
            dst[t] = val_ptr[s] + brow_start[lo] * w + offset[c] - offset[first[s]]
            stride[t] = w
    return dst, stride, trans
