"""Gauss–Newton with a backtracking (Armijo) line search, the alternative to the trust region.

The Gauss–Newton system of a problem with a free gauge is singular, so it is solved with a tiny fixed
Levenberg damping (``GN_DAMPING`` times Ceres's LM diagonal); the line search then picks the step length.
"""

from __future__ import annotations

import numpy as np

from raybundle.optim.evaluate import BundleEvaluator, BundleState
from raybundle.optim.levenberg_marquardt import MinimizerResult, forcing_term
from raybundle.optim.linear.base import LinearSolver
from raybundle.optim.minimizer import Linearized, Timer, compute_step, make_record
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import Termination

GN_DAMPING = 1e-8
ARMIJO_C1 = 1e-4
MAX_BACKTRACKS = 30


def gauss_newton_line_search(evaluator: BundleEvaluator, state: BundleState, options: SolverOptions,
                             solver: LinearSolver, timer: Timer) -> MinimizerResult:
    cost, _ = evaluator.residuals(state)
    if not np.isfinite(cost):
        return MinimizerResult(state, cost, Termination.FAILURE, "initial cost is not finite (a point lies on a "
                               "camera plane)", [])
    lz = Linearized(evaluator, evaluator.linearize(state), options)
    gradient0 = lz.gradient_max_norm
    records = [make_record(0, cost, 0.0, gradient0, 0.0, 0.0, 0, True, timer, options)]

    def done(termination: Termination, message: str) -> MinimizerResult:
        return MinimizerResult(state, cost, termination, message, records)

    while True:
        if lz.gradient_max_norm <= options.gradient_tolerance:
            return done(Termination.CONVERGENCE, "gradient tolerance reached")
        if len(records) > options.max_num_iterations:
            return done(Termination.NO_CONVERGENCE, f"maximum number of iterations reached "
                                                    f"({options.max_num_iterations})")
        if timer.elapsed() > options.max_solver_time_in_seconds:
            return done(Termination.NO_CONVERGENCE, "maximum solver time reached")
        step = compute_step(evaluator, lz, GN_DAMPING, solver, forcing_term(options, lz.gradient_max_norm, gradient0),
                            timer)
        if step is None:
            return done(Termination.FAILURE, "the Gauss–Newton system could not be solved")
        if step.norm <= options.parameter_tolerance * (state.norm() + options.parameter_tolerance):
            return done(Termination.CONVERGENCE, "parameter tolerance reached")
        if not step.directional_derivative < 0.0:
            return done(Termination.FAILURE, "the step is not a descent direction")
        alpha = 1.0
        for _ in range(MAX_BACKTRACKS):
            candidate = evaluator.plus(state, alpha * step.dc, alpha * step.dp)
            new_cost, _ = evaluator.residuals(candidate)
            if np.isfinite(new_cost) and new_cost <= cost + ARMIJO_C1 * alpha * step.directional_derivative:
                break
            alpha *= 0.5
        else:
            return done(Termination.CONVERGENCE, "the line search found no decrease")
        old_cost, state, cost = cost, candidate, new_cost
        lz = None  # the old Jacobians go first: two sets at once would be the solve's peak memory
        lz = Linearized(evaluator, evaluator.linearize(state), options)
        records.append(make_record(len(records), cost, old_cost - cost, lz.gradient_max_norm, alpha * step.norm,
                                   alpha, step.linear_iterations, True, timer, options))
        if old_cost - cost <= options.function_tolerance * old_cost:
            return done(Termination.CONVERGENCE, "function tolerance reached")
