"""sparse_schur: sparse LDLᵀ of the reduced camera system with QDLDL (AMD ordering).

CHOLMOD through scikit-sparse would be the first choice, but scikit-sparse builds from source and needs the
SuiteSparse headers, so it does not install from the package registry alone. QDLDL ships wheels; the
symbolic analysis (ordering and elimination tree) is done once and each trial only refactorises numerically.
"""

from __future__ import annotations

import numpy as np
import qdldl

from raybundle.optim.linear.base import LinearSolution, register
from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


@register("sparse_schur")
class SparseSchur:
    name = "sparse_schur"

    def __init__(self, structure: SchurStructure, max_iterations: int = 0) -> None:
        self.matrix, self.perm = structure.sparse_matrix(full=False, fmt="csc")
        self.factor = None

    def solve(self, system: ReducedSystem, tolerance: float = 0.0) -> LinearSolution:
        self.matrix.data = system.data[self.perm]
        try:
            if self.factor is None:
                self.factor = qdldl.Solver(self.matrix, upper=True)
            else:
                self.factor.update(self.matrix, upper=True)
        except ValueError:
            return LinearSolution(system.rhs * 0.0, 1, False)
        x = self.factor.solve(system.rhs)
        return LinearSolution(x, 1, bool(np.all(np.isfinite(x))))
