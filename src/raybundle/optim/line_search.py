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
        return MinimizerResult(state, cost, Termination.FAILURE, "initial cost is not finite", [])
    lz = Linearized(evaluator, evaluator.linearize(state), options)
    records = [make_record(0, cost, 0.0, np.nan, 0.0, 0.0, 0, True, timer, options)]
    gradient0 = np.nan
    while True:
        if len(records) > options.max_num_iterations:
            return MinimizerResult(state, cost, Termination.NO_CONVERGENCE, "maximum number of iterations "
                                   f"reached ({options.max_num_iterations})", records)
        if timer.elapsed() > options.max_solver_time_in_seconds:
            return MinimizerResult(state, cost, Termination.NO_CONVERGENCE, "maximum solver time reached",
                                   records)
        step = compute_step(evaluator, lz, GN_DAMPING, solver, forcing_term(options, records[-1].gradient_max_norm,
                                                                            gradient0), timer)
        if step is None:
            return MinimizerResult(state, cost, Termination.FAILURE, "the Gauss–Newton system could not be "
                                   "solved", records)
        records[-1].gradient_max_norm = step.gradient_max_norm
        if np.isnan(gradient0):
            gradient0 = step.gradient_max_norm
        if step.gradient_max_norm <= options.gradient_tolerance:
            return MinimizerResult(state, cost, Termination.CONVERGENCE, "gradient tolerance reached", records)
        if step.norm <= options.parameter_tolerance * (state.norm() + options.parameter_tolerance):
            return MinimizerResult(state, cost, Termination.CONVERGENCE, "parameter tolerance reached", records)
        if not step.directional_derivative < 0.0:
            return MinimizerResult(state, cost, Termination.FAILURE, "the step is not a descent direction",
                                   records)
        alpha = 1.0
        for _ in range(MAX_BACKTRACKS):
            candidate = evaluator.plus(state, alpha * step.dc, alpha * step.dp)
            new_cost, _ = evaluator.residuals(candidate)
            if np.isfinite(new_cost) and new_cost <= cost + ARMIJO_C1 * alpha * step.directional_derivative:
                break
            alpha *= 0.5
        else:
            return MinimizerResult(state, cost, Termination.CONVERGENCE, "line search found no decrease",
                                   records)
        old_cost, state, cost = cost, candidate, new_cost
        records.append(make_record(len(records), cost, old_cost - cost, np.nan, alpha * step.norm, alpha,
                                   step.linear_iterations, True, timer, options))
        if old_cost - cost <= options.function_tolerance * old_cost:
            return MinimizerResult(state, cost, Termination.CONVERGENCE, "function tolerance reached", records)
        lz = Linearized(evaluator, evaluator.linearize(state), options)
