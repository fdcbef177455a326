"""``raybundle ba``: bundle-adjust a BAL problem."""

from __future__ import annotations

import json

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    check_outputs,
    fail,
    nonnegative_float,
    positive_int,
    strict_report,
    write_json,
)


def add_parser(sub) -> None:
    p = sub.add_parser("ba", help="bundle-adjust a BAL problem",
                       description="Bundle-adjust a BAL problem (.txt or .bz2) with sparse Levenberg–Marquardt.")
    p.add_argument("input", help="BAL problem file (.txt or .bz2)")
    p.add_argument("-o", "--output", help="write the adjusted problem here as BAL (.txt or .bz2)")
    p.add_argument("--report", help="write a JSON summary to this file")
    p.add_argument("--json", action="store_true", help="print the JSON summary on standard output")
    p.add_argument("--linear-solver", default="auto",
                   choices=["auto", "dense_schur", "sparse_schur", "iterative_schur"])
    p.add_argument("--minimizer", default="levenberg_marquardt",
                   choices=["levenberg_marquardt", "gauss_newton_line_search"])
    p.add_argument("--loss", default="trivial", help="trivial, or huber|cauchy|soft_l1|arctan|tukey:SCALE (px)")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--function-tolerance", type=nonnegative_float, default=1e-6)
    p.add_argument("--threads", type=positive_int, default=None, help="numba threads (default: all cores)")
    p.add_argument("--drop-behind", action="store_true",
                   help="drop the points that lie behind a camera observing them before solving (default: warn)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_ba)


# More than this fraction of the points behind their cameras is not a problem to adjust (a sign convention mix-up,
# a wrong file) before solving, and not a solution after it.
MAX_BEHIND_FRACTION = 0.5


# A point this many times farther from the median point than the median spread is no measurement: its Jacobian
# vanishes (a point at 1e300 keeps its residual whatever the solver does).
FAR_FACTOR = 1e8


def _far_point(problem) -> int | None:
    """The first point absurdly far from the others (see FAR_FACTOR), or None."""
    import numpy as np

    if problem.num_points < 2:
        return None
    centre = np.median(problem.points, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        dist = np.linalg.norm(problem.points - centre, axis=1)
    scale = max(float(np.median(dist)), 1e-12)
    far = np.flatnonzero(~(dist <= FAR_FACTOR * scale))
    return int(far[0]) if far.size else None


def _warn(message: str) -> None:
    import sys

    print(f"raybundle: warning: {message}", file=sys.stderr)


def run_ba(args) -> int:
    import math

    import numba
    import numpy as np

    from raybundle._resources import available_memory_mb, peak_rss_mb
    from raybundle._warmup import bundle_adjustment_kernels, load_in_background
    from raybundle.errors import InputError
    from raybundle.io.bal import read_bal, write_bal
    from raybundle.io.transaction import OutputFiles
    from raybundle.optim.bundle import bundle_adjust, estimate_memory_mb
    from raybundle.optim.options import SolverOptions
    from raybundle.optim.summary import TABLE_HEADER, Termination, format_iteration
    from raybundle.robust.loss import Loss

    try:
        loss = Loss.parse(args.loss)
    except ValueError as exc:
        return fail(f"--loss: {exc}", EXIT_BAD_INPUT)
    if args.max_iterations < 0:
        return fail("--max-iterations must be >= 0", EXIT_BAD_INPUT)
    if problem_with_path := check_outputs({"-o": args.output, "--report": args.report}):
        return fail(problem_with_path, EXIT_BAD_INPUT)
    # Load the cached kernels (numba's start-up, then one kernel after another) while the file is read.
    parallel = (args.threads or numba.config.NUMBA_NUM_THREADS) > 1
    loading = load_in_background(bundle_adjustment_kernels(parallel), parallel)
    try:
        problem = read_bal(args.input)
    except InputError as exc:
        return fail(str(exc), EXIT_BAD_INPUT)
    say = (lambda *a, **k: None) if args.quiet or args.json else print
    say(f"{args.input}: {problem.num_cameras} cameras, {problem.num_points} points, "
        f"{problem.num_observations} observations")
    if problem.num_observations == 0:
        return fail(f"{args.input}: the problem has no observations; there is nothing to adjust", EXIT_BAD_INPUT)
    if (far := _far_point(problem)) is not None:
        return fail(f"{args.input}: point {far} lies at {problem.points[far].tolist()}, more than "
                    f"{FAR_FACTOR:g} times farther from the scene's median point than the median point is; such "
                    "a point cannot be adjusted (a corrupt value?)", EXIT_BAD_INPUT)
    behind = problem.points_behind()
    cheirality = {"points_behind_before": int(behind.sum()), "points_dropped": 0}
    if behind.mean() > MAX_BEHIND_FRACTION:
        return fail(f"{args.input}: {int(behind.sum())} of {problem.num_points} points lie behind a camera that "
                    "observes them; is the file in BAL's convention (cameras look down -z)?", EXIT_BAD_INPUT)
    if behind.any() and args.drop_behind:
        problem = problem.without_points(behind)
        seen = np.bincount(problem.observations.image, minlength=problem.num_images)
        if np.any(seen == 0):
            return fail(f"{args.input}: --drop-behind leaves image {int(np.argmin(seen))} with no observation",
                        EXIT_BAD_INPUT)
        cheirality["points_dropped"] = int(behind.sum())
        say(f"dropped {int(behind.sum())} points behind their cameras: {problem.num_points} points, "
            f"{problem.num_observations} observations left")
    elif behind.any():
        _warn(f"{int(behind.sum())} of {problem.num_points} points lie behind a camera that observes them; "
              "--drop-behind removes them before solving")
    # Refused before it starts rather than killed by the kernel half-way: the solve's memory grows with the
    # observations, and a few MB of bz2 can describe millions.
    need, have = estimate_memory_mb(problem), available_memory_mb()
    if have is not None and need > have:
        return fail(f"{args.input}: solving needs about {need:,.0f} MB ({problem.num_observations:,} observations, "
                    f"{problem.num_points:,} points) and {have:,.0f} MB is available (RAYBUNDLE_MEMORY_MB sets the "
                    "figure)", EXIT_BAD_INPUT)
    last = [0.0]

    def show(rec) -> None:
        say(format_iteration(rec, last[0]), flush=True)
        last[0] = rec.elapsed_seconds

    options = SolverOptions(linear_solver_type=args.linear_solver, minimizer=args.minimizer, loss=loss,
                            max_num_iterations=args.max_iterations, function_tolerance=args.function_tolerance,
                            num_threads=args.threads, callbacks=[show])
    say(TABLE_HEADER)
    loading.join()
    summary = bundle_adjust(problem, options=options)
    say(summary.full_report())
    report = {
        "input": args.input,
        "num_cameras": summary.num_cameras,
        "num_images": summary.num_images,
        "num_points": summary.num_points,
        "num_observations": summary.num_observations,
        "initial_cost": summary.initial_cost,
        "final_cost": summary.final_cost,
        "initial_rms_px": summary.initial_rms_px,
        "final_rms_px": summary.final_rms_px,
        "iterations": summary.num_iterations,
        "termination": summary.termination.value,
        "message": summary.message,
        "linear_solver": summary.linear_solver_type,
        "loss": args.loss,
        "solve_seconds": summary.total_seconds,
        "time_breakdown": vars(summary.times),
        "history": [{"iteration": r.iteration, "cost": r.cost, "elapsed_seconds": r.elapsed_seconds,
                     "step_is_successful": r.step_is_successful} for r in summary.iterations],
    }
    if summary.termination is Termination.FAILURE:
        return fail(f"bundle adjustment failed: {summary.message}", EXIT_FAILURE)
    if not (math.isfinite(summary.final_cost) and math.isfinite(summary.final_rms_px)):
        return fail(f"bundle adjustment failed: the final cost is not finite ({summary.final_cost}); nothing "
                    "written", EXIT_FAILURE)
    behind_after = problem.points_behind()
    cheirality["points_behind_after"] = int(behind_after.sum())
    report["cheirality"] = cheirality
    report["peak_rss_mb"] = {"solve": peak_rss_mb()}
    if behind_after.mean() > MAX_BEHIND_FRACTION:
        return fail(f"bundle adjustment failed: {int(behind_after.sum())} of {problem.num_points} points end behind "
                    "a camera that observes them; nothing written", EXIT_FAILURE)
    if behind_after.any():
        _warn(f"after solving, {int(behind_after.sum())} of {problem.num_points} points lie behind a camera that "
              "observes them")
    try:
        # Both files or neither: staged beside their targets, renamed together.
        with OutputFiles({"-o": args.output, "--report": args.report}) as out:
            if args.report:
                write_json(out.path("--report"), report)
            if args.output:
                write_bal(out.path("-o"), problem)
            out.commit()
    except (OSError, InputError) as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    for path in (args.report, args.output):
        if path:
            say(f"wrote {path}")
    if args.json:
        print(json.dumps(strict_report(report), indent=2))
    return EXIT_OK
