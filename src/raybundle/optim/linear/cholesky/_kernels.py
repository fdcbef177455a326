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
