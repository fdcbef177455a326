"""``raybundle ba``: bundle-adjust a BAL problem."""

from __future__ import annotations

import json

from raybundle.cli._common import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    fail,
    nonnegative_float,
    positive_int,
    prepare_output,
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
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_ba)


def run_ba(args) -> int:
    import numba

    from raybundle._warmup import bundle_adjustment_kernels, load_in_background
    from raybundle.errors import InputError
    from raybundle.io.bal import read_bal, write_bal
    from raybundle.optim.bundle import bundle_adjust
    from raybundle.optim.options import SolverOptions
    from raybundle.optim.summary import TABLE_HEADER, Termination, format_iteration
    from raybundle.robust.loss import Loss

    try:
        loss = Loss.parse(args.loss)
    except ValueError as exc:
        return fail(f"--loss: {exc}", EXIT_BAD_INPUT)
    if args.max_iterations < 0:
        return fail("--max-iterations must be >= 0", EXIT_BAD_INPUT)
    for flag, path in (("-o", args.output), ("--report", args.report)):
        if path and (problem_with_path := prepare_output(flag, path)):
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
    try:
        if args.report:
            write_json(args.report, report, say)
        if args.output:
            write_bal(args.output, problem)
            say(f"wrote {args.output}")
    except OSError as exc:
        return fail(f"could not write the results: {exc}", EXIT_FAILURE)
    if args.json:
        print(json.dumps(report, indent=2))
    return EXIT_OK
