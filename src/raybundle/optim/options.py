"""How bundle adjustment solves: Ceres's option names and default values."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from raybundle.robust.loss import Loss

MINIMIZERS = ("levenberg_marquardt", "gauss_newton_line_search")
LINEAR_SOLVER_TYPES = ("auto", "dense_schur", "sparse_schur", "iterative_schur")


@dataclass
class SolverOptions:
    """Options of the non-linear least-squares solver (defaults are Ceres's).

    minimizer: ``levenberg_marquardt`` (trust region) or ``gauss_newton_line_search``.
    linear_solver_type: one of ``LINEAR_SOLVER_TYPES``; ``auto`` picks by the size of the reduced system.
    max_num_iterations, max_solver_time_in_seconds: hard limits.
    function_tolerance: stop when |Δcost| ≤ function_tolerance·cost.
    gradient_tolerance: stop when ‖g‖∞ ≤ gradient_tolerance.
    parameter_tolerance: stop when ‖δ‖ ≤ parameter_tolerance·(‖x‖ + parameter_tolerance).
    initial/max/min_trust_region_radius, min_relative_decrease: the trust-region schedule.
    min_lm_diagonal, max_lm_diagonal: clamp of diag(JᵀJ) in the LM damping.
    jacobi_scaling: scale Jacobian columns by 1/(1 + ‖column‖) before damping, as Ceres does.
    max_linear_solver_iterations, eta, eta_min: PCG cap and the range of the inexact-Newton forcing term.
    loss: robust loss on each observation's residual.
    num_threads: numba threads (None: numba's default).
    callbacks: called with each ``IterationRecord`` as it is made.
    """

    minimizer: str = "levenberg_marquardt"
    linear_solver_type: str = "auto"
    max_num_iterations: int = 50
    max_solver_time_in_seconds: float = 1e6
    function_tolerance: float = 1e-6
    gradient_tolerance: float = 1e-10
    parameter_tolerance: float = 1e-8
    initial_trust_region_radius: float = 1e4
    max_trust_region_radius: float = 1e16
    min_trust_region_radius: float = 1e-32
    min_relative_decrease: float = 1e-3
    min_lm_diagonal: float = 1e-6
    max_lm_diagonal: float = 1e32
    jacobi_scaling: bool = True
    max_linear_solver_iterations: int = 500
    eta: float = 0.1
    eta_min: float = 0.01
    loss: Loss = field(default_factory=Loss)
    num_threads: int | None = None
    callbacks: list[Callable] = field(default_factory=list)

    def check(self) -> None:
        if self.minimizer not in MINIMIZERS:
            raise ValueError(f"minimizer must be one of {MINIMIZERS}, got {self.minimizer!r}")
        if self.linear_solver_type not in LINEAR_SOLVER_TYPES:
            raise ValueError(f"linear_solver_type must be one of {LINEAR_SOLVER_TYPES}, "
                             f"got {self.linear_solver_type!r}")
        if self.max_num_iterations < 0:
            raise ValueError("max_num_iterations must be >= 0")
        for name in ("function_tolerance", "gradient_tolerance", "parameter_tolerance",
                     "max_solver_time_in_seconds", "min_lm_diagonal", "eta"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.min_trust_region_radius <= self.initial_trust_region_radius <= self.max_trust_region_radius:
            raise ValueError("need 0 < min_trust_region_radius <= initial_trust_region_radius "
                             "<= max_trust_region_radius")
        if not 0 < self.eta_min <= self.eta < 1:
            raise ValueError("need 0 < eta_min <= eta < 1")
        if self.max_lm_diagonal < self.min_lm_diagonal:
            raise ValueError("max_lm_diagonal must be >= min_lm_diagonal")
        if self.max_linear_solver_iterations < 1:
            raise ValueError("max_linear_solver_iterations must be >= 1")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError("num_threads must be >= 1")
