"""Preconditioners for the reduced camera system: Schur–Jacobi, the inverse of S's diagonal blocks."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


class SchurJacobi:
    """M⁻¹ = blockdiag(S_aa)⁻¹, inverted per size class in one batched call (Ceres's SCHUR_JACOBI)."""

    def __init__(self, structure: SchurStructure) -> None:
        self.structure = structure
        bsize, boff = structure.bsize, structure.boff
        squares = bsize * bsize
        # The diagonal blocks laid end to end, and for each size class where its blocks sit in S's storage.
        self.value_start = np.concatenate([[0], np.cumsum(squares)[:-1]]).astype(np.int64)
        self.classes = []
        for k in np.unique(bsize):
            blocks = np.flatnonzero(bsize == k)
            within = np.arange(k * k)
            self.classes.append((int(k), structure.slot[structure.row_ptr[blocks]][:, None] + within,
                                 self.value_start[blocks][:, None] + within))
        owner = np.repeat(np.arange(bsize.size), squares)
        within = np.arange(int(squares.sum())) - np.repeat(self.value_start, squares)
        rows = boff[owner] + within // bsize[owner]
        cols = boff[owner] + within % bsize[owner]
        order = sp.csr_matrix((np.arange(1, rows.size + 1, dtype=np.float64), (rows, cols)),
                              shape=(structure.n,) * 2)
        order.sort_indices()
        self.perm = order.data.astype(np.int64) - 1
        self.matrix = order.copy()
        self.values = np.empty(rows.size)

    def update(self, system: ReducedSystem) -> bool:
        for k, storage, target in self.classes:
            stack = system.data[storage].reshape(-1, k, k)
            stack = 0.5 * (stack + np.transpose(stack, (0, 2, 1)))
            try:
                self.values[target] = np.linalg.inv(stack).reshape(-1, k * k)
            except np.linalg.LinAlgError:
                return False
        self.matrix.data = self.values[self.perm]
        return bool(np.all(np.isfinite(self.values)))

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.matrix @ x
