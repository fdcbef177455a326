"""Levenberg–Marquardt as a trust-region method, following Ceres's TrustRegionMinimizer and LM strategy.

Each iteration solves (JᵀJ + D/Δ)·δ = −Jᵀr with D Ceres's clamped, Jacobi-scaled diagonal and Δ the trust
region radius. The step quality ρ = actual / predicted cost decrease drives the radius: on success
Δ ← Δ / max(1/3, 1 − (2ρ − 1)³) (Nielsen 1999), on failure Δ ← Δ / ν with ν doubling each time.
"""

from __future__ import annotations

import numpy as np

from raybundle.optim.evaluate import BundleEvaluator, BundleState
from raybundle.optim.linear.base import LinearSolver
from raybundle.optim.minimizer import Linearized, Timer, compute_step, make_record
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import IterationRecord, Termination


class MinimizerResult:
    def __init__(self, state, cost, termination, message, records) -> None:
        self.state: BundleState = state
        self.cost: float = cost
        self.termination: Termination = termination
        self.message: str = message
        self.records: list[IterationRecord] = records


def forcing_term(options: SolverOptions, gradient: float, gradient0: float) -> float:
    """Inexact-Newton forcing η_k = clip(‖g_k‖/‖g_0‖, eta_min, eta) (Eisenstat & Walker 1996, in spirit).

    Far from the minimum a loose solve is enough; near it the tolerance tightens, but only to ``eta_min``,
    since a tighter solve costs many CG iterations and buys almost no reduction of the LM iteration count.
    """
    if not gradient0 > 0.0:
        return options.eta
    return float(min(options.eta, max(gradient / gradient0, options.eta_min)))


def levenberg_marquardt(evaluator: BundleEvaluator, state: BundleState, options: SolverOptions,
                        solver: LinearSolver, timer: Timer) -> MinimizerResult:
    t0 = timer.elapsed()
    cost, _ = evaluator.residuals(state)
    t0 = timer.add("evaluation", timer.start + t0)
    if not np.isfinite(cost):
        return MinimizerResult(state, cost, Termination.FAILURE, "initial cost is not finite (a point lies on a "
                               "camera plane)", [])
    lz = Linearized(evaluator, evaluator.linearize(state), options)
    timer.add("jacobian", t0)
    radius = options.initial_trust_region_radius
    decrease_factor = 2.0
    gradient0 = lz.gradient_max_norm
    records = [make_record(0, cost, 0.0, gradient0, 0.0, radius, 0, True, timer, options)]
    x_norm = state.norm()

    def done(termination: Termination, message: str) -> MinimizerResult:
        return MinimizerResult(state, cost, termination, message, records)

    while True:
        if lz.gradient_max_norm <= options.gradient_tolerance:
            return done(Termination.CONVERGENCE, f"gradient tolerance reached: {lz.gradient_max_norm:.3e} <= "
                                                 f"{options.gradient_tolerance:.3e}")
        if len(records) > options.max_num_iterations:
            return done(Termination.NO_CONVERGENCE, f"maximum number of iterations reached "
                                                    f"({options.max_num_iterations})")
        if timer.elapsed() > options.max_solver_time_in_seconds:
            return done(Termination.NO_CONVERGENCE, "maximum solver time reached")
        eta = forcing_term(options, lz.gradient_max_norm, gradient0)
        step = compute_step(evaluator, lz, 1.0 / radius, solver, eta, timer)
        it = len(records)
        if step is not None and step.norm <= options.parameter_tolerance * (x_norm + options.parameter_tolerance):
            return done(Termination.CONVERGENCE, f"parameter tolerance reached: |step| {step.norm:.3e}")
        success = converged = False
        cost_change, rho = 0.0, -np.inf
        if step is not None and step.model_cost_change > 0.0:
            t0 = timer.elapsed()
            candidate = evaluator.plus(state, step.dc, step.dp)
            new_cost, _ = evaluator.residuals(candidate)
            timer.add("evaluation", timer.start + t0)
            if np.isfinite(new_cost):
                cost_change = cost - new_cost
                rho = cost_change / step.model_cost_change
                success = rho > options.min_relative_decrease
                converged = abs(cost_change) <= options.function_tolerance * cost
        step_norm = 0.0 if step is None else step.norm
        linear_iterations = 0 if step is None else step.linear_iterations
        if success or (converged and cost_change > 0.0):
            old_cost, state, cost = cost, candidate, new_cost
            x_norm = state.norm()
            radius = min(options.max_trust_region_radius, radius / max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3))
            decrease_factor = 2.0
            t0 = timer.elapsed()
            # The old Jacobians go first: two sets at once would be the solve's peak memory.
            lz = step = None
            lz = Linearized(evaluator, evaluator.linearize(state), options)
            timer.add("jacobian", timer.start + t0)
            records.append(make_record(it, cost, old_cost - cost, lz.gradient_max_norm, step_norm, radius,
                                       linear_iterations, True, timer, options))
            if converged:
                return done(Termination.CONVERGENCE, f"function tolerance reached: |cost change|/cost = "
                                                     f"{abs(cost_change) / old_cost:.3e} <= "
                                                     f"{options.function_tolerance:.3e}")
            continue
        radius /= decrease_factor
        decrease_factor *= 2.0
        records.append(make_record(it, cost, cost_change, lz.gradient_max_norm, step_norm, radius,
                                   linear_iterations, False, timer, options))
        if converged:
            return done(Termination.CONVERGENCE, "function tolerance reached")
        if radius < options.min_trust_region_radius:
            return done(Termination.CONVERGENCE, "minimum trust region radius reached")
