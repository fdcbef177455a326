"""bundle_adjust: refine cameras, poses and points of a ``BundleProblem`` by sparse non-linear least squares."""

from __future__ import annotations

import logging

import numpy as np

from raybundle._threads import thread_limits
from raybundle.optim.config import BundleConfig
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.optim.levenberg_marquardt import levenberg_marquardt
from raybundle.optim.line_search import gauss_newton_line_search
from raybundle.optim.linear import LINEAR_SOLVERS, choose_linear_solver
from raybundle.optim.minimizer import Timer
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import BundleSummary, Termination
from raybundle.robust.loss import Loss
from raybundle.scene.bundle_problem import BundleProblem

log = logging.getLogger(__name__)

MINIMIZERS = {
    "levenberg_marquardt": levenberg_marquardt,
    "gauss_newton_line_search": gauss_newton_line_search,
}


# Bytes the solver holds at its peak per observation, point and pair of observations that share a point (the
# Schur complement's couplings): a fit to tracemalloc peaks of two-iteration solves, from tracks of one (2.3M
# observations, 1.9 GB) to tracks of twelve, rounded up by about a third so that it errs high; and what any solve
# holds whatever its size (the structures' small arrays, the history), which dominates below ~10k observations.
_BYTES_PER_OBSERVATION, _BYTES_PER_POINT, _BYTES_PER_PAIR = 300.0, 800.0, 170.0
_BYTES_ANY_SOLVE = 8 * 2**20


def estimate_memory_mb(problem: BundleProblem) -> float:
    """The memory ``bundle_adjust`` will take for ``problem`` at its peak, in MiB (an estimate that errs high,
    beside what the problem itself holds)."""
    track = np.bincount(problem.observations.point, minlength=problem.num_points).astype(np.float64)
    pairs = float(np.sum(track * (track - 1.0)) / 2.0)
    total = (_BYTES_ANY_SOLVE + _BYTES_PER_OBSERVATION * problem.num_observations
             + _BYTES_PER_POINT * problem.num_points + _BYTES_PER_PAIR * pairs)
    return total / 2**20


def reprojection_rms(evaluator: BundleEvaluator, state) -> float:
    """RMS reprojection error in pixels (unwhitened, no loss)."""
    cost, r = evaluator.residuals(state, Loss())
    if not np.isfinite(cost) or r.shape[0] == 0:
        return float("nan") if r.shape[0] else 0.0
    pixels = r / evaluator.inv_sigma[:, None]
    return float(np.sqrt(np.mean(np.sum(pixels**2, axis=1))))


def bundle_adjust(problem: BundleProblem, config: BundleConfig | None = None,
                  options: SolverOptions | None = None) -> BundleSummary:
    """Minimise the (robustified) reprojection error of ``problem`` in place and return a summary.

    The problem's cameras, poses and points are overwritten with the refined values (unless the solve fails
    before its first step). See ``BundleConfig`` for what is held constant and how the gauge is treated.
    ``options.num_threads`` holds for the call only: numba's thread count is the caller's again afterwards.
    """
    config = config or BundleConfig()
    options = options or SolverOptions()
    options.check()
    with thread_limits(numba_threads=options.num_threads):
        return _solve(problem, config, options)


def _check_convergence(result) -> None:
    """Convergence means a finite cost, and a cost that fell (or a start already at a stationary point): a stopping
    test met without a single accepted step (a point at 1e300 whose Jacobian vanishes, a model that cannot move)
    is NO_CONVERGENCE, and a cost that is not finite is FAILURE."""
    if result.termination is not Termination.CONVERGENCE:
        return
    if not np.isfinite(result.cost):
        result.termination = Termination.FAILURE
        result.message = f"the cost is not finite ({result.cost}); {result.message}"
    elif not any(r.step_is_successful for r in result.records[1:]) and not result.message.startswith("gradient"):
        result.termination = Termination.NO_CONVERGENCE
        result.message = f"the cost did not fall from its initial value ({result.message})"


def _solve(problem: BundleProblem, config: BundleConfig, options: SolverOptions) -> BundleSummary:
    timer = Timer()
    evaluator = BundleEvaluator(problem, config, options.loss)
    solver_name = options.linear_solver_type
    if solver_name == "auto":
        solver_name = choose_linear_solver(evaluator.structure.n)
    solver = LINEAR_SOLVERS[solver_name](evaluator.structure, options.max_linear_solver_iterations)
    timer.add("other", timer.start)
    state = evaluator.initial_state()
    initial_rms = reprojection_rms(evaluator, state)
    minimize = MINIMIZERS[options.minimizer]
    # numba's threads do the parallel work. A second pool of BLAS threads spinning on the same cores after each
    # small dense factorisation stalls both (seen here: 1.4 ms solves taking 20–600 ms), so BLAS runs serially.
    with thread_limits(blas_threads=1):
        result = minimize(evaluator, state, options, solver, timer)
    _check_convergence(result)
    if result.termination is not Termination.FAILURE or result.records:
        evaluator.write_back(result.state, problem)
    final_rms = reprojection_rms(evaluator, result.state)
    initial_cost = result.records[0].cost if result.records else result.cost
    summary = BundleSummary(
        termination=result.termination,
        message=result.message,
        initial_cost=initial_cost,
        final_cost=result.cost,
        initial_rms_px=initial_rms,
        final_rms_px=final_rms,
        num_cameras=problem.num_cameras,
        num_images=problem.num_images,
        num_points=problem.num_points,
        num_observations=problem.num_observations,
        num_parameters=evaluator.num_parameters,
        linear_solver_type=solver_name,
        iterations=result.records,
    )
    summary.times = timer.finish()
    summary.total_seconds = timer.elapsed()
    log.info(summary.brief_report())
    return summary
