"""Preconditioners for the reduced camera system: Schur–Jacobi, the inverse of S's diagonal blocks."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


class SchurJacobi:
    """M⁻¹ = blockdiag(S_aa)⁻¹, inverted per size class in one batched call (Ceres's SCHUR_JACOBI)."""

    def __init__(self, structure: SchurStructure) -> None:
        self.structure = structure
        rows, cols = [], []
        for a in range(structure.num_blocks):
            k, o = structure.bsize[a], structure.boff[a]
            ii, jj = np.divmod(np.arange(k * k), k)
            rows.append(o + ii)
            cols.append(o + jj)
        rows_all = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
        cols_all = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
        self.matrix = sp.csr_matrix((np.zeros(rows_all.size), (rows_all, cols_all)), shape=(structure.n,) * 2)
        # Position in the concatenated block values of each entry of the CSR data.
        order = sp.csr_matrix((np.arange(1, rows_all.size + 1, dtype=np.float64), (rows_all, cols_all)),
                              shape=(structure.n,) * 2)
        order.sort_indices()
        self.matrix.sort_indices()
        self.perm = order.data.astype(np.int64) - 1

    def update(self, system: ReducedSystem) -> bool:
        blocks = system.diagonal_blocks()
        values = np.empty(sum(b.size for b in blocks))
        starts = np.concatenate([[0], np.cumsum([b.size for b in blocks])]).astype(np.int64)
        sizes = self.structure.bsize
        for k in np.unique(sizes):
            idx = np.flatnonzero(sizes == k)
            stack = np.stack([blocks[i] for i in idx])
            stack = 0.5 * (stack + np.transpose(stack, (0, 2, 1)))
            try:
                inv = np.linalg.inv(stack)
            except np.linalg.LinAlgError:
                return False
            for j, i in enumerate(idx):
                values[starts[i]:starts[i + 1]] = inv[j].ravel()
        self.matrix.data = values[self.perm]
        return bool(np.all(np.isfinite(values)))

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.matrix @ x
