"""Start-up costs: the first ``raybundle sfm`` on an empty numba cache, and ``raybundle ba`` in a fresh process.

(a) The README's main job, ``raybundle sfm data/unityhall -o out/unityhall --calibration
data/unityhall/calibration.txt``, as a newcomer runs it after ``pip install``: ``src/`` and ``data/unityhall`` are
copied to a temporary folder without any ``__pycache__`` (numba keeps its cache there), and the job runs twice
from the copy, each time in a fresh process: the first compiles every kernel it needs, the second loads them.
CPU seconds are those of the process and of the compiling processes it starts (``RUSAGE_CHILDREN``);
compilation is single-threaded, so CPU time is the stable measure on a busy machine and wall time the one the
newcomer sees.

(b) ``raybundle ba`` on ladybug-49 against pycolmap's Ceres bundle adjuster, each in a fresh process with a warm
cache, alternating, ``--runs`` times. Both adjust the same problem, the *front* observations of ladybug-49
written to one BAL file (pycolmap gives a point behind its camera a zero residual; see bundle_adjustment.py),
with 2 threads and Ceres's function tolerance. From each run's own per-iteration history: the time until the
accepted cost is within 0.1 % (and 1 %) of the best final cost of all runs, measured from the start of the solve
and from the start of the process (raybundle: when the CLI printed that iteration's row; pycolmap: the child's
clock when it called the adjuster, plus the adjuster's own offsets; interpreter start, imports and reading the
file included for both). raybundle's solve pays no kernel loading: the CLI loads the cached kernels in a thread
while it reads the file, which the process-start numbers include.

    python benchmarks/startup.py [--part a|b|all] [--runs 5] [--src PATH/TO/src] [--out benchmarks/results]

``--src`` measures another checkout's ``src/`` (e.g. a ``git worktree`` of an older commit) the same way.
Writes ``startup.md`` and ``startup.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _common import _atomic_write_text, base_environment  # noqa: E402

MAIN_JOB = ["sfm", "data/unityhall", "-o", "out/unityhall", "--calibration", "data/unityhall/calibration.txt"]
LADYBUG = "data/ladybug-49.txt.bz2"
THREADS = 2
TOLERANCES = {"1%": 1e-2, "0.1%": 1e-3}
FUNCTION_TOLERANCE = 1e-6
_ROW = re.compile(r"^\s*(\d+)\s+[-+0-9.]+e[-+]\d+\s")  # a row of the CLI's iteration table
_COMPILED = re.compile(r"compiled (\S+) in ([0-9.]+) s \(CPU\)")


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _env(src: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(src), *filter(None, [os.environ.get("PYTHONPATH")])])
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[name] = str(THREADS)
    return env


def _timed(cmd: list[str], cwd: Path, env: dict, timeout: float) -> dict:
    """Run cmd; wall seconds, CPU seconds of it and its children, output."""
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}: {proc.stderr[-2000:]}")
    return {"wall_seconds": wall, "cpu_seconds": cpu, "stdout": proc.stdout}


# ---------------------------------------------------------------------------
# (a) the main job on an empty cache
# ---------------------------------------------------------------------------


def part_a(src: Path, timeout: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="raybundle-cold-") as tmp:
        root = Path(tmp)
        shutil.copytree(src, root / "src", ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copytree(REPO / "data" / "unityhall", root / "data" / "unityhall")
        env = _env(root / "src")
        cmd = [sys.executable, "-m", "raybundle.cli", *MAIN_JOB]
        runs = {}
        for label in ("first", "second"):
            print(f"(a) {label} run of the main job ...", flush=True)
            res = _timed(cmd, root, env, timeout)
            res["compiled_groups"] = {g: float(s) for g, s in _COMPILED.findall(res.pop("stdout"))}
            runs[label] = res
            print(f"    wall {res['wall_seconds']:.1f} s, CPU {res['cpu_seconds']:.1f} s", flush=True)
            shutil.rmtree(root / "out", ignore_errors=True)
        runs["cache_index_files"] = sum(1 for _ in (root / "src").rglob("*.nbi"))
    return runs


# ---------------------------------------------------------------------------
# (b) raybundle ba vs pycolmap, fresh processes, warm cache
# ---------------------------------------------------------------------------


def _front_problem(path: Path) -> None:
    """ladybug-49's front observations as a plain BAL file (what both solvers read)."""
    import bz2

    import numpy as np
    from _bundle_adjustment import problems as ba

    raw = path.with_suffix(".raw.txt")
    raw.write_bytes(bz2.decompress((REPO / LADYBUG).read_bytes()))
    import _peers

    arrays, _ = ba.front_problem(*_peers.read_bal(raw))
    raw.unlink()
    ba.write_bal_arrays(path, *arrays)
    assert np.all(_peers.front_mask(*_peers.read_bal(path)[:4]))


def _run_raybundle(src: Path, problem: Path, workdir: Path, threads: int | None, timeout: float) -> dict:
    report = workdir / "ba-report.json"
    cmd = [sys.executable, "-m", "raybundle.cli", "ba", str(problem), "--report", str(report),
           "--max-iterations", "100", "--function-tolerance", str(FUNCTION_TOLERANCE)]
    if threads is not None:
        cmd += ["--threads", str(threads)]
    spawn = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=workdir, env=_env(src), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, bufsize=1)
    assert proc.stdout is not None
    rows = []
    for line in proc.stdout:
        now = time.perf_counter() - spawn
        m = _ROW.match(line)
        if m:
            rows.append((int(m.group(1)), now))
    err = proc.stderr.read() if proc.stderr else ""
    if proc.wait(timeout=timeout) != 0:
        raise RuntimeError(f"raybundle ba exited with {proc.returncode}: {err[-2000:]}")
    process_seconds = time.perf_counter() - spawn
    data = json.loads(report.read_text())
    history = data["history"]
    assert [it for it, _ in rows] == [h["iteration"] for h in history], "table rows and history disagree"
    accepted = [dict(h, process_seconds=at) for (_, at), h in zip(rows, history, strict=True)
                if h["step_is_successful"]]
    return {"final_cost": data["final_cost"], "iterations": data["iterations"], "history": accepted,
            "solve_seconds": data["solve_seconds"], "process_seconds": process_seconds,
            "linear_solver": data["linear_solver"]}


_PYCOLMAP_CHILD = r"""
import json, sys, time
t_start = time.time()
sys.path.insert(0, sys.argv[3])
import _peers
import pycolmap  # noqa: F401
arrays = _peers.read_bal(sys.argv[1])
t_call = time.time()
res = _peers.run_pycolmap(*arrays, threads=int(sys.argv[4]), max_num_iterations=100,
                          function_tolerance=float(sys.argv[5]))
out = {k: res[k] for k in ("final_cost", "iterations", "history", "solve_seconds", "setup_seconds")}
out["t_start"], out["t_call"] = t_start, t_call
json.dump(out, open(sys.argv[2], "w"))
"""


def _run_pycolmap(problem: Path, workdir: Path, timeout: float) -> dict:
    out = workdir / "pycolmap.json"
    cmd = [sys.executable, "-c", _PYCOLMAP_CHILD, str(problem), str(out), str(HERE), str(THREADS),
           str(FUNCTION_TOLERANCE)]
    spawn_epoch, spawn = time.time(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=workdir, env=_env(REPO / "src"), capture_output=True, text=True, timeout=timeout,
                          check=False)
    process_seconds = time.perf_counter() - spawn
    if proc.returncode != 0:
        raise RuntimeError(f"pycolmap child exited with {proc.returncode}: {proc.stderr[-2000:]}")
    res = json.loads(out.read_text())
    # The history's clock starts when the adjuster is built, after the conversion (setup_seconds) that follows
    # t_call; small pieces in between (a cost evaluation) are not counted, in pycolmap's favour.
    offset = res["t_call"] - spawn_epoch + res["setup_seconds"]
    history = [dict(h, process_seconds=offset + h["elapsed_seconds"]) for h in res["history"]]
    return {"final_cost": res["final_cost"], "iterations": res["iterations"], "history": history,
            "solve_seconds": res["solve_seconds"], "process_seconds": process_seconds,
            "interpreter_to_script_seconds": res["t_start"] - spawn_epoch}


def _time_to(history: list[dict], best: float, rtol: float, key: str) -> float | None:
    for h in history:
        if h["cost"] is not None and h["cost"] <= best * (1.0 + rtol):
            return float(h[key])
    return None


def part_b(src: Path, runs: int, timeout: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="raybundle-ba-") as tmp:
        workdir = Path(tmp)
        problem = workdir / "ladybug-49-front.txt"
        _front_problem(problem)
        print("(b) warming the cache (one short solve per thread count) ...", flush=True)
        for threads in ([], ["--threads", "1"]):
            _timed([sys.executable, "-m", "raybundle.cli", "ba", str(problem), "--quiet", "--max-iterations", "2",
                    *threads], workdir, _env(src), timeout)
        solvers = {"raybundle": lambda: _run_raybundle(src, problem, workdir, None, timeout),
                   "raybundle-1-thread": lambda: _run_raybundle(src, problem, workdir, 1, timeout),
                   "pycolmap": lambda: _run_pycolmap(problem, workdir, timeout)}
        results: dict[str, list[dict]] = {name: [] for name in solvers}
        for r in range(runs):
            for name, run in solvers.items():
                res = run()
                results[name].append(res)
                print(f"(b) run {r + 1}/{runs} {name:20s} final {res['final_cost']:.6e}  {res['iterations']} it  "
                      f"solve {res['solve_seconds']:.3f} s  process {res['process_seconds']:.3f} s", flush=True)
    best = min(res["final_cost"] for rs in results.values() for res in rs)
    summary = {}
    for name, rs in results.items():
        entry = {}
        for key in ("elapsed_seconds", "process_seconds"):
            for tol_name, tol in TOLERANCES.items():
                values = [_time_to(res["history"], best, tol, key) for res in rs]
                finite = [v for v in values if v is not None]
                entry[f"{key}_to_{tol_name}"] = {"median": statistics.median(finite) if finite else None,
                                                 "all": values}
        entry["solve_seconds_median"] = statistics.median(res["solve_seconds"] for res in rs)
        entry["process_seconds_median"] = statistics.median(res["process_seconds"] for res in rs)
        entry["iterations"] = [res["iterations"] for res in rs]
        summary[name] = entry
    return {"best_cost": best, "summary": summary, "runs": results}


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


def _s(x, spec=".2f") -> str:
    return "—" if x is None else format(x, spec)


def _ratio(a, b) -> str:
    return "—" if a is None or not b else f"{a / b:.2f}×"


def markdown(report: dict) -> str:
    env = report["environment"]
    lines = ["# Start-up: the first `raybundle sfm` and `raybundle ba` in a fresh process", "",
             f"- **Date**: {env['date']}; **machine**: {env['cpu']}, {env['logical_cores']} logical cores; load "
             f"average at start {', '.join(f'{v:.2f}' for v in env['load_average'] or [])}",
             f"- **Versions**: Python {env['python']}, "
             + ", ".join(f"{k} {v}" for k, v in env["versions"].items() if v) + f"; raybundle sources `{report['src']}`"
             f" (git {env['git_commit']}{', dirty' if env['git_dirty'] else ''})",
             "- Method: see the docstring of `benchmarks/startup.py`. Wall times depend on what else runs on the "
             "machine; CPU times much less.", ""]
    a = report.get("a")
    if a:
        lines += ["## (a) The main job on an empty numba cache", "",
                  "`raybundle " + " ".join(MAIN_JOB) + "` from a copy of `src/` and `data/unityhall` without "
                  "`__pycache__`, two fresh processes one after the other.", "",
                  "| run | wall s | CPU s (process and children) |", "|---|---:|---:|"]
        for label in ("first", "second"):
            lines.append(f"| {label} | {_s(a[label]['wall_seconds'], '.1f')} | {_s(a[label]['cpu_seconds'], '.1f')} |")
        groups = a["first"]["compiled_groups"]
        if groups:
            lines += ["", "CPU seconds per kernel group in the first run (each group compiled in one process): "
                      + ", ".join(f"{g} {s:.1f}" for g, s in groups.items()) + f"; {a['cache_index_files']} cache "
                      "index files written."]
        lines.append("")
    b = report.get("b")
    if b:
        s = b["summary"]
        py = s["pycolmap"]
        lines += ["## (b) ladybug-49: `raybundle ba` vs pycolmap/Ceres, fresh processes, warm cache", "",
                  f"Best final cost {b['best_cost']:.6e}; medians over {len(b['runs']['pycolmap'])} alternating runs "
                  f"of each; {THREADS} threads unless stated.", "",
                  "| solver | solve → 0.1 % s | ratio | process → 0.1 % s | ratio | solve → 1 % s | process → 1 % s "
                  "| solve s | process s | iterations |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, e in s.items():
            t_solve = e["elapsed_seconds_to_0.1%"]["median"]
            t_proc = e["process_seconds_to_0.1%"]["median"]
            lines.append(
                f"| {name} | {_s(t_solve, '.3f')} | {_ratio(t_solve, py['elapsed_seconds_to_0.1%']['median'])} "
                f"| {_s(t_proc, '.3f')} | {_ratio(t_proc, py['process_seconds_to_0.1%']['median'])} "
                f"| {_s(e['elapsed_seconds_to_1%']['median'], '.3f')} "
                f"| {_s(e['process_seconds_to_1%']['median'], '.3f')} "
                f"| {_s(e['solve_seconds_median'], '.3f')} | {_s(e['process_seconds_median'], '.3f')} "
                f"| {', '.join(map(str, e['iterations']))} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=["a", "b", "all"], default="all")
    p.add_argument("--runs", type=int, default=5, help="(b): alternating runs of each solver")
    p.add_argument("--src", type=Path, default=REPO / "src", help="the raybundle sources to measure")
    p.add_argument("--out", type=Path, default=HERE / "results")
    p.add_argument("--timeout", type=float, default=1800.0)
    args = p.parse_args(argv)
    src = args.src.resolve()
    shown = str(src.relative_to(REPO)) if src.is_relative_to(REPO) else str(src)
    report = {"environment": base_environment(["numpy", "numba", "llvmlite", "pycolmap"]), "src": shown}
    if args.part in ("a", "all"):
        report["a"] = part_a(src, args.timeout)
    if args.part in ("b", "all"):
        report["b"] = part_b(src, args.runs, args.timeout)
    args.out.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(args.out / "startup.json", json.dumps(report, indent=1) + "\n")
    _atomic_write_text(args.out / "startup.md", markdown(report) + "\n")
    print(f"wrote {args.out / 'startup.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
