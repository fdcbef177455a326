"""The ``raybundle`` command line: subcommands named after the stage functions they call.

Exit codes: 0 success, 1 solver failure, 2 bad input. Heavy imports happen inside the subcommands, so that
``--help`` and argument errors answer at once.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _nonnegative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got {text}")
    return value


def _add_ba(sub) -> None:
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
    p.add_argument("--function-tolerance", type=_nonnegative_float, default=1e-6)
    p.add_argument("--threads", type=_positive_int, default=None, help="numba threads (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run_ba)


def _prepare_output(flag: str, path: str) -> str | None:
    """Create the folder of an output path; return an error message if the path cannot be written."""
    import os

    if os.path.isdir(path):
        return f"{flag} {path}: is a folder, expected a file name"
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as exc:
        return f"{flag} {path}: cannot create its folder ({exc.strerror or exc})"
    if not os.access(os.path.dirname(os.path.abspath(path)), os.W_OK):
        return f"{flag} {path}: its folder is not writable"
    return None


def run_ba(args) -> int:
    from raybundle.errors import InputError
    from raybundle.io.atomic import atomic_write
    from raybundle.io.bal import read_bal, write_bal
    from raybundle.optim.bundle import bundle_adjust
    from raybundle.optim.options import SolverOptions
    from raybundle.optim.summary import TABLE_HEADER, Termination, format_iteration
    from raybundle.robust.loss import Loss

    try:
        loss = Loss.parse(args.loss)
    except ValueError as exc:
        return _fail(f"--loss: {exc}", EXIT_BAD_INPUT)
    if args.max_iterations < 0:
        return _fail("--max-iterations must be >= 0", EXIT_BAD_INPUT)
    for flag, path in (("-o", args.output), ("--report", args.report)):
        if path and (problem_with_path := _prepare_output(flag, path)):
            return _fail(problem_with_path, EXIT_BAD_INPUT)
    try:
        problem = read_bal(args.input)
    except InputError as exc:
        return _fail(str(exc), EXIT_BAD_INPUT)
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
        return _fail(f"bundle adjustment failed: {summary.message}", EXIT_FAILURE)
    try:
        if args.report:
            with atomic_write(args.report) as fh:
                json.dump(report, fh, indent=2)
            say(f"wrote {args.report}")
        if args.output:
            write_bal(args.output, problem)
            say(f"wrote {args.output}")
    except OSError as exc:
        return _fail(f"could not write the results: {exc}", EXIT_FAILURE)
    if args.json:
        print(json.dumps(report, indent=2))
    return EXIT_OK


def _fail(message: str, code: int) -> int:
    print(f"raybundle: error: {message}", file=sys.stderr)
    return code


SUBCOMMANDS: dict[str, Callable] = {"ba": _add_ba}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="raybundle", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version="raybundle 0.1.0")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS.values():
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)


if __name__ == "__main__":
    sys.exit(main())
