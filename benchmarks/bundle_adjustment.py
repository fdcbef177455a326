"""Bundle adjustment, side by side: raybundle (each linear solver) vs pycolmap/Ceres vs the SciPy Cookbook.

Run ``python benchmarks/bundle_adjustment.py`` (``--quick`` for the small problems only, ``--help`` for the
rest). It writes ``bundle_adjustment.md`` (tables), ``bundle_adjustment.json`` (raw numbers and histories) and
``bundle_adjustment_ladybug.png`` (convergence on ladybug-49) into ``--out`` (default benchmarks/results);
``--render-only`` rewrites ``bundle_adjustment.md`` from the ``bundle_adjustment.json`` there. The BAL files are
read from ``$RAYBUNDLE_DATASETS/bal``. The parts live in ``_bundle_adjustment/``: config, problems, solvers (the
child processes), runner (the parent's runs and checks) and report.

Every solver gets exactly the same problem: each BAL file or seeded synthetic scene is reduced once to its
"front" observations (BAL convention P_z < 0: pycolmap gives a point behind its camera a zero residual), points
and cameras left without observations are dropped and re-indexed, and the result is written to one temporary
BAL file that raybundle reads with ``raybundle.read_bal`` and the peers with ``_peers.read_bal``. All solvers
minimise 0.5·Σ‖r‖² with the BAL camera model and no robust loss; the initial costs must agree to 1e-6.

Each (problem, solver) runs in a fresh child process (this script with ``--child``), one after another, so
that each reports its own peak memory (``ru_maxrss``) and none disturbs another. raybundle's numba cache is
warmed once before the timed runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

# The parent process imports only the standard library until every child has run: on Linux a child's
# ru_maxrss starts at the high-water mark of the process it was forked from (the kernel carries it across
# exec), so a heavy parent would inflate the peak memory of every small child. numpy, raybundle, _peers and
# the peers are imported inside the functions that the children run.

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # _common, _peers, _bundle_adjustment

from _bundle_adjustment.config import (  # noqa: E402  (needs the path above)
    BAL_PROBLEMS,
    CERES_FUNCTION_TOLERANCE,
    DENSE_SCHUR_MAX_UNKNOWNS,
    INITIAL_COST_RTOL,
    MAX_NUM_ITERATIONS,
    PLOT_PROBLEM,
    PROBLEMS,
    QUICK_PROBLEMS,
    RAYBUNDLE_SOLVERS,
    SOLVERS,
    THREADS,
)
from _bundle_adjustment.report import _secs, _targets, plot_convergence, render_markdown, to_json  # noqa: E402
from _bundle_adjustment.runner import build_problem, environment, run_child, run_problem, run_startup  # noqa: E402
from _bundle_adjustment.solvers import _peak_mib, child_main  # noqa: E402
from _common import datasets_dir, render_only, write_report  # noqa: E402


def _names(text: str, known: list[str], what: str, aliases: dict | None = None) -> list[str]:
    out = []
    for name in (n.strip() for n in text.split(",") if n.strip()):
        expanded = (aliases or {}).get(name, [name])
        for n in expanded:
            if n not in known:
                raise SystemExit(f"unknown {what} {n!r}; known: {', '.join(known)}")
            if n not in out:
                out.append(n)
    return out


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--problems", help=f"comma-separated, default all: {','.join(PROBLEMS)}")
    p.add_argument("--solvers", help=f"comma-separated, default all: {','.join(SOLVERS)} "
                                     "('raybundle' = the three raybundle linear solvers)")
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--quick", action="store_true", help=f"only {','.join(QUICK_PROBLEMS)} (for development)")
    p.add_argument("--repeat", type=int, default=1, help="runs per (problem, solver); reports the median by solve time")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds allowed per child process")
    p.add_argument("--no-preload-kernels", dest="preload_kernels", action="store_false",
                   help="count the loading of raybundle's cached numba kernels in its solve times (by default each "
                        "raybundle child loads them with a tiny solve first, as pycolmap's children load its library "
                        "at import; the loading is part of the start-up figure)")
    p.add_argument("--no-startup", action="store_true", help="skip the CLI start-up measurement")
    p.add_argument("--render-only", action="store_true",
                   help="run nothing: rewrite bundle_adjustment.md in --out from the bundle_adjustment.json there")
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error("--repeat must be >= 1")
    if args.quick and args.problems:
        p.error("--quick and --problems are exclusive")
    args.problem_list = QUICK_PROBLEMS if args.quick else (
        _names(args.problems, PROBLEMS, "problem") if args.problems else PROBLEMS)
    args.solver_list = _names(args.solvers, SOLVERS, "solver", {"raybundle": RAYBUNDLE_SOLVERS}) \
        if args.solvers else SOLVERS
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.render_only:
        return render_only(args.out, "bundle_adjustment", render_markdown)
    if not args.no_startup or any(name in BAL_PROBLEMS for name in args.problem_list):
        datasets_dir("bal")  # exits now, with a message, rather than after the other problems
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="raybundle-ba-bench-") as tmp:
        workdir = Path(tmp)
        env = environment(workdir, args.timeout)
        print(f"bundle adjustment benchmark: {', '.join(args.problem_list)} x {', '.join(args.solver_list)}; "
              f"{env['cpu']}, {env['logical_cores']} cores, {THREADS} threads", flush=True)
        report = {
            "environment": env,
            "config": {"problems": args.problem_list, "solvers": args.solver_list, "quick": args.quick,
                       "repeat": args.repeat, "preload_kernels": args.preload_kernels, "threads": THREADS,
                       "max_num_iterations": MAX_NUM_ITERATIONS,
                       "ceres_function_tolerance": CERES_FUNCTION_TOLERANCE,
                       "dense_schur_max_unknowns": DENSE_SCHUR_MAX_UNKNOWNS, "initial_cost_rtol": INITIAL_COST_RTOL,
                       "objective": "0.5*sum(|r|^2), BAL camera model, no loss, front observations only",
                       "parent_peak_mib_before_children": _peak_mib()},
        }
        warm_bal, _ = build_problem("warm-up", workdir, args.timeout)
        if any(s.startswith("raybundle-") for s in args.solver_list):
            warm = run_child({"kind": "warmup", "path": str(warm_bal), "threads": THREADS}, workdir, args.timeout)
            report["warmup"] = warm
            print(f"[warm-up] numba cache: {_secs(warm.get('process_seconds'))} s "
                  f"({warm.get('numba_cache_misses', warm.get('error'))} kernels compiled)", flush=True)
            probe = {s.removeprefix("raybundle-"): run_child(
                {"kind": "probe", "path": str(warm_bal), "threads": THREADS,
                 "linear_solver": s.removeprefix("raybundle-")}, workdir, args.timeout)
                for s in args.solver_list if s.startswith("raybundle-")}
            report["kernel_load_probe"] = probe
            print("[warm-up] first-solve overhead in a fresh process (kernel load): " + ", ".join(
                f"{k} {v['load']:.2f} s" if "load" in v else f"{k} error" for k, v in probe.items()), flush=True)
        entries = [run_problem(name, args.solver_list, args, workdir, warm_bal) for name in args.problem_list]
        report["problems"] = entries
        if not args.no_startup:
            st = run_startup(args.timeout)
            report["startup"] = st
            if "median_seconds" in st:
                print(f"[start-up] raybundle ba --max-iterations 1: median {st['median_seconds']:.3f} s, "
                      f"max {st['max_seconds']:.3f} s", flush=True)
            else:
                print(f"[start-up] failed: {st.get('error')}", flush=True)
    by_name = {e["name"]: e for e in entries}
    report["targets"] = _targets(by_name, report.get("startup"))

    report, md = write_report(out_dir, "bundle_adjustment", report, render_markdown, to_json)
    written = [out_dir / "bundle_adjustment.md", out_dir / "bundle_adjustment.json"]
    plot_name = next((n for n in (PLOT_PROBLEM, "ladybug-shrink") if n in by_name), None)
    if plot_name is not None:
        plot_convergence(by_name[plot_name], out_dir / "bundle_adjustment_ladybug.png")
        written.append(out_dir / "bundle_adjustment_ladybug.png")
    print()
    print(md)
    print(f"wrote {', '.join(map(str, written))}" + (f" (plot: {plot_name})" if plot_name else ""))
    bad = [c for e in entries for c in e["checks"] if c.startswith(("MISMATCH", "ERROR"))]
    if bad:
        print(f"{len(bad)} error(s) or mismatch(es); see the notes in the report", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        sys.exit(child_main(sys.argv[2]))
    sys.exit(main())
