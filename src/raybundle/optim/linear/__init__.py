"""Linear solvers for the reduced camera system, registered by Ceres's linear_solver_type names."""

from raybundle.optim.linear import dense_schur, iterative_schur, sparse_schur  # noqa: F401  (registration)
from raybundle.optim.linear.base import LINEAR_SOLVERS, LinearSolution, LinearSolver


def choose_linear_solver(num_reduced: int) -> str:
    """The ``auto`` choice: dense Cholesky while the reduced system is small, sparse LDLᵀ beyond.

    Dense factorisation costs n³/3 and wins below about a thousand unknowns (~110 cameras with BAL
    intrinsics), where sparse bookkeeping dominates.
    """
    return "dense_schur" if num_reduced <= 1000 else "sparse_schur"


__all__ = ["LINEAR_SOLVERS", "LinearSolution", "LinearSolver", "choose_linear_solver"]
