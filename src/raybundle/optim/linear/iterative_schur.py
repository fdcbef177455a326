"""iterative_schur: preconditioned conjugate gradients on the explicit reduced camera system.

The tolerance is the forcing term of an inexact Newton method (Nocedal & Wright §7.1): the LM loop passes
η_k and CG stops once ‖S·x − b‖ ≤ η_k·‖b‖.
"""

from __future__ import annotations

import numpy as np

from raybundle.optim.linear.base import LinearSolution, register
from raybundle.optim.linear.preconditioners import SchurJacobi
from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


def conjugate_gradients(matvec, precondition, b: np.ndarray, tolerance: float, max_iterations: int):
    """Solve A·x = b for SPD A; returns (x, iterations, converged)."""
    x = np.zeros_like(b)
    r = b.copy()
    b_norm = np.linalg.norm(b)
    if b_norm == 0.0:
        return x, 0, True
    z = precondition(r)
    p = z.copy()
    rz = r @ z
    for it in range(1, max_iterations + 1):
        q = matvec(p)
        pq = p @ q
        if not pq > 0.0:
            return x, it, it > 1
        alpha = rz / pq
        x += alpha * p
        r -= alpha * q
        if np.linalg.norm(r) <= tolerance * b_norm:
            return x, it, True
        z = precondition(r)
        rz_new = r @ z
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, max_iterations, True


@register("iterative_schur")
class IterativeSchur:
    name = "iterative_schur"

    def __init__(self, structure: SchurStructure, max_iterations: int = 500) -> None:
        self.matrix, self.perm = structure.sparse_matrix(full=True, fmt="csr")
        self.preconditioner = SchurJacobi(structure)
        self.max_iterations = max_iterations

    def solve(self, system: ReducedSystem, tolerance: float = 0.1) -> LinearSolution:
        self.matrix.data = system.data[self.perm]
        if not self.preconditioner.update(system):
            return LinearSolution(system.rhs * 0.0, 0, False)
        x, iterations, ok = conjugate_gradients(self.matrix.__matmul__, self.preconditioner.apply, system.rhs,
                                                tolerance, self.max_iterations)
        return LinearSolution(x, iterations, ok and bool(np.all(np.isfinite(x))))
