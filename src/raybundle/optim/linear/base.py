"""The linear-solver protocol for the reduced camera system, and its registry (Ceres's linear_solver_type)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from raybundle.optim.linear.schur import ReducedSystem, SchurStructure


@dataclass
class LinearSolution:
    """The camera step (n,), the solver's iteration count (1 for direct solvers) and whether it succeeded."""

    step: np.ndarray
    iterations: int
    ok: bool


class LinearSolver(Protocol):
    """Solves S·x = rhs for one trial; made once per problem, so it may keep symbolic work between calls."""

    name: str

    def solve(self, system: ReducedSystem, tolerance: float) -> LinearSolution: ...


class LinearSolverFactory(Protocol):
    def __call__(self, structure: SchurStructure, max_iterations: int) -> LinearSolver: ...


LINEAR_SOLVERS: dict[str, LinearSolverFactory] = {}


def register(name: str):
    def wrap(factory):
        LINEAR_SOLVERS[name] = factory
        return factory

    return wrap
