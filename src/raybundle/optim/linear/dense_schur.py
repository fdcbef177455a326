"""dense_schur: the reduced camera system as a dense matrix, factorised by LAPACK's Cholesky (dpotrf)."""

from __future__ import annotations

from scipy.linalg import lapack

from raybundle.optim.linear.base import LinearSolution, register
from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


@register("dense_schur")
class DenseSchur:
    name = "dense_schur"

    def __init__(self, structure: SchurStructure, max_iterations: int = 0) -> None:
        self.structure = structure

    def solve(self, system: ReducedSystem, tolerance: float = 0.0) -> LinearSolution:
        factor, info = lapack.dpotrf(system.dense(), lower=0, clean=0, overwrite_a=1)
        if info != 0:
            return LinearSolution(system.rhs * 0.0, 1, False)
        x, info = lapack.dpotrs(factor, system.rhs, lower=0)
        return LinearSolution(x, 1, info == 0)
