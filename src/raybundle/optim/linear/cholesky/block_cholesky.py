"""Block-sparse supernodal Cholesky factorisation of the reduced camera system S = L·Lᵀ.

The fill-reducing order is chosen on the graph of blocks (one node per camera-side block, weighted by its size),
so dense blocks stay dense; the symbolic analysis (order, elimination tree, supernodes, the map from S's block
storage into the factor's panels) is done once, and each call of ``factorize`` only refactorises numerically,
left-looking over supernodes with BLAS for the large products (Ng & Peyton 1993; Chen et al. 2008, CHOLMOD).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from raybundle._validation import as_array, check_indices
from raybundle.optim.linear.cholesky import _kernels

Ordering = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _natural(xadj: np.ndarray, adj: np.ndarray, weight: np.ndarray) -> np.ndarray:
    return np.arange(weight.shape[0], dtype=np.int64)


def _reverse_cuthill_mckee(xadj: np.ndarray, adj: np.ndarray, weight: np.ndarray) -> np.ndarray:
    graph = sp.csr_matrix((np.ones(adj.shape[0]), adj, xadj), shape=(weight.shape[0],) * 2)
    return reverse_cuthill_mckee(graph, symmetric_mode=True).astype(np.int64)


# Block orderings by name: each maps the block graph (CSR xadj (B+1,), adj; no self loops) and the block sizes
# (B,) to an elimination order (B,), order[k] being the block eliminated k-th.
ORDERINGS: dict[str, Ordering] = {
    "minimum_degree": _kernels.minimum_degree,
    "reverse_cuthill_mckee": _reverse_cuthill_mckee,
    "natural": _natural,
}


@dataclass
class BlockCholeskyOptions:
    """How the factorisation is analysed.

    ordering: a name in ``ORDERINGS``, or "auto" (default) to try them all (in that order) and keep the order of
    least flops.
    relax_width, relax_zeros: supernode amalgamation; consecutive block columns merge into a supernode of up to
    relax_width[t] scalar columns while at most relax_zeros[t] of its stored values are explicit zeros (the last
    fraction applies to any width). Wider supernodes do more of the work in BLAS at the price of those zeros.
    """

    ordering: str = "auto"
    relax_width: tuple[int, ...] = (16, 48, 128)
    relax_zeros: tuple[float, ...] = (0.8, 0.1, 0.05, 0.02)

    def check(self) -> None:
        if self.ordering != "auto" and self.ordering not in ORDERINGS:
            raise ValueError(f"ordering must be 'auto' or one of {sorted(ORDERINGS)}, got {self.ordering!r}")
        if len(self.relax_zeros) != len(self.relax_width) + 1:
            raise ValueError("relax_zeros needs one more entry than relax_width")
        if any(w <= 0 for w in self.relax_width) or list(self.relax_width) != sorted(self.relax_width):
            raise ValueError(f"relax_width must be positive and ascending, got {self.relax_width}")
        if any(not 0.0 <= z <= 1.0 for z in self.relax_zeros):
            raise ValueError(f"relax_zeros must lie in [0, 1], got {self.relax_zeros}")


@dataclass
class OrderingCost:
    """Scalar nonzeros of L (diagonal included) and Cholesky flops (Σ over columns of count²) of one order."""

    nnz: int
    flops: float


def _block_graph(row_ptr: np.ndarray, col: np.ndarray, num_blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric adjacency (CSR xadj (B+1,), adj) of the upper block pattern, without self loops."""
    rows = np.repeat(np.arange(num_blocks), np.diff(row_ptr))
    off = rows != col
    upper = sp.coo_matrix((np.ones(int(off.sum())), (rows[off], col[off])), shape=(num_blocks, num_blocks))
    graph = (upper + upper.T).tocsr()
    graph.sort_indices()
    return graph.indptr.astype(np.int64), graph.indices.astype(np.int64)


def _analyse_order(xadj, adj, bsize, order, max_flops):
    """Postorder ``order`` along its elimination tree: (order, iperm, parent, structures, cost), None past max_flops."""
    num_blocks = bsize.shape[0]
    iperm = np.empty(num_blocks, dtype=np.int64)
    iperm[order] = np.arange(num_blocks)
    post = _kernels.postorder(_kernels.elimination_tree(xadj, adj, iperm))
    order = order[post]  # a postorder has the same fill and makes every supernode a run of consecutive columns
    iperm[order] = np.arange(num_blocks)
    parent = _kernels.elimination_tree(xadj, adj, iperm)
    ptr, rows, nnz, flops, complete = _kernels.column_structure(xadj, adj, iperm, parent, bsize[order], max_flops)
    if not complete:
        return None
    return order, iperm, parent, ptr, rows, OrderingCost(int(nnz), float(flops))


class BlockCholesky:
    """Cholesky factor of a symmetric positive definite block-sparse S, analysed once, refactorised per call.

    row_ptr (B+1,), col (K,): the upper block pattern of S (a ≤ b; each row's columns ascending, the diagonal
    block first); bsize (B,): block sizes. S's values come to ``factorize`` as one flat array holding the
    blocks in pattern order, S_ab row-major with shape (bsize[a], bsize[b]) and the diagonal blocks in full,
    as ``SchurStructure`` stores them.

    After construction: ``perm`` (B,) the block elimination order (perm[k] is eliminated k-th), ``ordering``
    the name of the order chosen, ``costs`` the cost of each order tried, ``nnz`` the scalar nonzeros of L,
    ``flops``, ``num_supernodes``, ``supernode_start`` (S+1,), ``stored`` (values held, amalgamation zeros
    included) and ``symbolic_seconds``.
    """

    def __init__(self, row_ptr, col, bsize, options: BlockCholeskyOptions | None = None) -> None:
        start = time.perf_counter()
        self.options = options or BlockCholeskyOptions()
        self.options.check()
        bsize = as_array("bsize", bsize, (None,), dtype=np.int64)
        num_blocks = bsize.shape[0]
        row_ptr = as_array("row_ptr", row_ptr, (num_blocks + 1,), dtype=np.int64)
        col = as_array("col", col, (None,), dtype=np.int64)
        _check_pattern(row_ptr, col, bsize)
        self.row_ptr, self.col, self.bsize = row_ptr, col, bsize
        self.num_blocks = num_blocks
        self.n = int(bsize.sum())
        rows = np.repeat(np.arange(num_blocks), np.diff(row_ptr))
        sizes = bsize[rows] * bsize[col]
        self.slot = np.zeros(col.shape[0], dtype=np.int64)
        np.cumsum(sizes[:-1], out=self.slot[1:])
        self.storage_size = int(sizes.sum())

        xadj, adj = _block_graph(row_ptr, col, num_blocks)
        names = list(ORDERINGS) if self.options.ordering == "auto" else [self.options.ordering]
        self.costs: dict[str, OrderingCost | None] = {}  # None: abandoned once costlier than the best
        best = None
        for name in names:
            order = np.asarray(ORDERINGS[name](xadj, adj, bsize), dtype=np.int64)
            if not np.array_equal(np.sort(order), np.arange(num_blocks)):
                raise ValueError(f"ordering {name!r} did not return a permutation of the blocks")
            analysed = _analyse_order(xadj, adj, bsize, order, np.inf if best is None else best[-1].flops)
            self.costs[name] = None if analysed is None else analysed[-1]
            if analysed is not None:
                best = (name, *analysed)
        self.ordering, self.perm, self.iperm, self.parent, ptr, struct, cost = best
        self.nnz, self.flops = cost.nnz, cost.flops

        width = bsize[self.perm]
        offset = np.zeros(num_blocks, dtype=np.int64)
        np.cumsum(width[:-1], out=offset[1:])
        first = _kernels.amalgamate(self.parent, ptr, struct, width,
                                    np.asarray(self.options.relax_width, dtype=np.int64),
                                    np.asarray(self.options.relax_zeros, dtype=np.float64))
        (brow_ptr, brow, brow_start, self._row_ptr, self._row, self._val_ptr, self._col_start,
         snode_of) = _kernels.supernode_layout(first, ptr, struct, width, offset)
        self.num_supernodes = first.shape[0] - 1
        self.supernode_start = self._col_start  # (S+1,) first scalar column of each supernode, factor order
        self._dst, self._stride, self._trans = _kernels.assembly_map(
            row_ptr, col, self.iperm, snode_of, self._col_start, offset, brow_ptr, brow, brow_start, self._val_ptr)
        self._snode_of_col = np.repeat(np.arange(self.num_supernodes), np.diff(self._col_start))
        # scalar_perm[i]: the scalar of S that comes i-th in the factor's order.
        old_offset = np.zeros(num_blocks, dtype=np.int64)
        np.cumsum(bsize[:-1], out=old_offset[1:])
        self.scalar_perm = (np.repeat(old_offset[self.perm] - offset, width) + np.arange(self.n)).astype(np.int64)
        self.stored = int(self._val_ptr[-1])  # values in the panels, explicit zeros of amalgamation included
        panel_work = int(np.max(np.diff(self._row_ptr))) * _kernels._WIDE_CHUNK
        update_work = _kernels.workspace_size(self._row_ptr, self._row, self._col_start, self._snode_of_col)
        self._work = np.empty(max(panel_work, update_work))
        self._lx = np.zeros(self.stored)
        self._factored = False
        self.symbolic_seconds = time.perf_counter() - start

    def factorize(self, data) -> bool:
        """Numeric factorisation of S from its block storage data (storage_size,); False if S is not SPD.

        Reuses the symbolic analysis: S's blocks are scattered into the supernode panels through index maps
        made at construction, then factorised in place. Raises ValueError on a wrong shape; a non-finite value
        makes a pivot fail, so it gives False.
        """
        data = np.ascontiguousarray(as_array("data", data, (self.storage_size,), finite=False))
        self._lx.fill(0.0)
        _kernels.scatter(data, self.row_ptr, self.col, self.slot, self.bsize, self._dst, self._stride, self._trans,
                         self._lx)
        self._factored = bool(_kernels.factorize(self._lx, self._row_ptr, self._row, self._val_ptr, self._col_start,
                                                 self._snode_of_col, self._work))
        return self._factored

    def solve(self, rhs) -> np.ndarray:
        """x (n,) or (n, m) with S·x = rhs for rhs (n,) or (n, m), by the last successful ``factorize``.

        Raises RuntimeError if there is none and ValueError on a wrong shape or a non-finite rhs.
        """
        if not self._factored:
            raise RuntimeError("solve needs a successful factorize first")
        rhs = np.asarray(rhs, dtype=np.float64)
        if rhs.ndim == 2:
            as_array("rhs", rhs, (self.n, None))
            return np.column_stack([self.solve(rhs[:, j]) for j in range(rhs.shape[1])]).reshape(rhs.shape)
        rhs = as_array("rhs", rhs, (self.n,))
        y = rhs[self.scalar_perm]
        _kernels.solve(self._lx, self._row_ptr, self._row, self._val_ptr, self._col_start, y)
        x = np.empty_like(y)
        x[self.scalar_perm] = y
        return x


def _check_pattern(row_ptr: np.ndarray, col: np.ndarray, bsize: np.ndarray) -> None:
    """Raise ValueError unless (row_ptr, col) is an upper block pattern with each diagonal block first."""
    num_blocks = bsize.shape[0]
    if num_blocks == 0:
        raise ValueError("bsize must hold at least one block")
    if np.any(bsize <= 0):
        raise ValueError("bsize must be positive")
    if row_ptr[0] != 0 or row_ptr[-1] != col.shape[0] or np.any(np.diff(row_ptr) < 1):
        raise ValueError("row_ptr must start at 0, end at len(col) and give every block row at least its diagonal")
    check_indices("col", col, num_blocks)
    rows = np.repeat(np.arange(num_blocks), np.diff(row_ptr))
    if np.any(col[row_ptr[:-1]] != np.arange(num_blocks)):
        raise ValueError("each block row must start with its diagonal block")
    if np.any(col < rows):
        raise ValueError("the pattern must be upper (col ≥ row)")
    step = np.diff(col)
    inner = np.ones(col.shape[0] - 1, dtype=bool) if col.shape[0] > 1 else np.zeros(0, dtype=bool)
    inner[row_ptr[1:-1] - 1] = False
    if np.any(step[inner] <= 0):
        raise ValueError("the columns of each block row must be strictly ascending")
