"""Pieces shared by the trust-region and line-search minimisers: damping, the Schur step, records, timers."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from raybundle.optim.evaluate import BundleEvaluator, Linearization
from raybundle.optim.linear import _kernels as schur_kernels
from raybundle.optim.linear.base import LinearSolver
from raybundle.optim.linear.schur import assemble, back_substitute
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import IterationRecord, TimeBreakdown


@dataclass
class Step:
    """A candidate step and what the linear model predicts for it."""

    dc: np.ndarray
    dp: np.ndarray
    model_cost_change: float
    linear_iterations: int
    directional_derivative: float  # gᵀδ

    @property
    def norm(self) -> float:
        return float(np.sqrt(self.dc @ self.dc + np.sum(self.dp**2)))


class Timer:
    """Accumulates wall time per part of the solve into a ``TimeBreakdown``."""

    def __init__(self) -> None:
        self.times = TimeBreakdown()
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def add(self, part: str, since: float) -> float:
        now = time.perf_counter()
        setattr(self.times, part, getattr(self.times, part) + now - since)
        return now

    def finish(self) -> TimeBreakdown:
        t = self.times
        t.other = max(self.elapsed() - t.evaluation - t.jacobian - t.schur - t.linear_solve, 0.0)
        return t


class Linearized:
    """A linearisation with its gradient Jᵀr and the diagonal of JᵀJ that the damping needs."""

    def __init__(self, evaluator: BundleEvaluator, lin: Linearization, options: SolverOptions) -> None:
        st = evaluator.structure
        self.lin = lin
        self.model_base = 0.5 * float(np.sum(lin.r**2))
        dc, self.gradient_cameras, dp, self.gradient_points = schur_kernels.diagonals_and_gradients(
            lin.jc, lin.jp, lin.r, st.bo_ptr, st.bo_obs, st.bo_side, st.bsize, st.boff, st.n, st.pt_ptr, st.pt_obs,
            st.point_var)
        self.gradient_max_norm = max(float(np.max(np.abs(self.gradient_cameras), initial=0.0)),
                                     float(np.max(np.abs(self.gradient_points), initial=0.0)))
        self.damping_cameras = _lm_diagonal(dc, options)
        self.damping_points = _lm_diagonal(dp, options)


def _lm_diagonal(diag: np.ndarray, options: SolverOptions) -> np.ndarray:
    """Ceres's LM diagonal, clamped in the Jacobi-scaled space and mapped back to the unscaled parameters."""
    if not options.jacobi_scaling:
        return np.clip(diag, options.min_lm_diagonal, options.max_lm_diagonal)
    scale = 1.0 / (1.0 + np.sqrt(diag))
    return np.clip(diag * scale**2, options.min_lm_diagonal, options.max_lm_diagonal) / scale**2


def compute_step(evaluator: BundleEvaluator, lz: Linearized, mu: float, solver: LinearSolver,
                 tolerance: float, timer: Timer) -> Step | None:
    """Solve (JᵀJ + μD)·δ = −Jᵀr by the Schur complement; None if the system could not be solved."""
    st = evaluator.structure
    lin = lz.lin
    t0 = time.perf_counter()
    system = assemble(st, lin.jc, lin.jp, lin.r, mu * lz.damping_cameras, mu * lz.damping_points)
    t0 = timer.add("schur", t0)
    if system is None:
        return None
    solution = solver.solve(system, tolerance)
    t0 = timer.add("linear_solve", t0)
    if not solution.ok:
        return None
    dc = solution.step
    dp, lin_cost = back_substitute(system, dc, lin.jc, lin.jp, lin.r)
    directional = float(lz.gradient_cameras @ dc + np.sum(lz.gradient_points * dp))
    timer.add("schur", t0)
    if not np.all(np.isfinite(dc)) or not np.all(np.isfinite(dp)):
        return None
    return Step(dc, dp, lz.model_base - lin_cost, solution.iterations, directional)


def make_record(iteration: int, cost: float, cost_change: float, gradient: float, step_norm: float,
                radius: float, linear_iterations: int, success: bool, timer: Timer, options: SolverOptions
                ) -> IterationRecord:
    rec = IterationRecord(iteration, cost, cost_change, gradient, step_norm, radius, linear_iterations, success,
                          timer.elapsed())
    for callback in options.callbacks:
        callback(rec)
    return rec
