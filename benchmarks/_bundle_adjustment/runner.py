"""The parent process: one child per build and per (problem, solver) run, the analysis of the runs, the start-up.

Only the standard library is imported here: on Linux a child's ``ru_maxrss`` starts at the high-water mark of
the process it was forked from (the kernel carries it across exec), so a heavy parent would inflate the peak
memory of every small child.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _common import OtherLoad, _ratio, base_environment, children_cpu_seconds

from .config import (
    DENSE_SCHUR_MAX_UNKNOWNS,
    INITIAL_COST_RTOL,
    MAX_NUM_ITERATIONS,
    OTHER_LOAD_WARN,
    STARTUP_RUNS,
    STARTUP_TARGET_S,
    THREAD_ENV,
    THREADS,
    TOLERANCES,
    ZERO_RESIDUAL_RTOL,
    bal_file,
)

ENTRY = Path(__file__).resolve().parents[1] / "bundle_adjustment.py"  # runs a child with --child SPEC


def time_to_within(history: list[dict], best: float, rtol: float) -> float | None:
    """Elapsed seconds of the first history point with cost ≤ best·(1 + rtol); None if never."""
    for h in history:
        if h["cost"] is not None and h["cost"] <= best * (1.0 + rtol):
            return float(h["elapsed_seconds"])
    return None


def child_env() -> dict:
    env = dict(os.environ)
    env.update(THREAD_ENV)
    return env



def run_child(spec: dict, workdir: Path, timeout: float) -> dict:
    """Run one child process; returns its result plus ``process_seconds``, or ``{"error": ...}``.

    Also ``other_cpu_fraction``: CPU time that other processes on the machine used while the child ran, as a
    fraction of all cores (0 on an idle machine; a sign of disturbed timings when large).
    """
    tag = f"{spec['kind']}-{os.getpid()}-{time.monotonic_ns()}"
    spec = {**spec, "out": str(workdir / f"{tag}.result.json")}
    spec_path = workdir / f"{tag}.spec.json"
    spec_path.write_text(json.dumps(spec))
    cmd = [sys.executable, str(ENTRY), "--child", str(spec_path)]
    load = OtherLoad(children_cpu_seconds)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s", "process_seconds": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    other = load.fraction(wall)
    out = Path(spec["out"])
    if proc.returncode != 0 or not out.exists():
        tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-6:]
        return {"error": f"exit status {proc.returncode}: " + " / ".join(tail), "process_seconds": wall,
                "other_cpu_fraction": other}
    result = json.loads(out.read_text())
    result["process_seconds"] = wall
    result["other_cpu_fraction"] = other
    out.unlink()
    spec_path.unlink()
    return result


def build_problem(name: str, workdir: Path, timeout: float) -> tuple[Path, dict]:
    """The front problem of ``name`` as a BAL file in ``workdir`` (made by a child), and its description."""
    path = workdir / f"{name}-front.txt"
    desc = run_child({"kind": "build", "name": name, "path": str(path)}, workdir, max(timeout, 600.0))
    if "error" in desc:
        raise RuntimeError(f"could not build problem {name}: {desc['error']}")
    return path, desc


def best_result(results: list[dict]) -> dict:
    """Of repeated runs, the one with the median solve time (all solve times are kept)."""
    ok = [r for r in results if "error" not in r]
    if not ok:
        return results[-1]
    ok.sort(key=lambda r: r["solve_seconds"])
    chosen = dict(ok[(len(ok) - 1) // 2])
    if len(results) > 1:
        chosen["solve_seconds_all"] = [r.get("solve_seconds") for r in results]
    return chosen


def run_problem(name: str, solvers: list[str], args, workdir: Path, warm_bal: Path) -> dict:
    t = time.perf_counter()
    path, desc = build_problem(name, workdir, args.timeout)
    print(f"[{name}] {desc['cameras']} cameras, {desc['points']} points, {desc['observations']} observations "
          f"(front; dropped {desc['dropped_observations']} observations, {desc['dropped_points']} points, "
          f"{desc['dropped_cameras']} cameras), built in {time.perf_counter() - t:.1f} s", flush=True)
    runs: dict[str, dict] = {}
    for solver in solvers:
        if solver == "raybundle-dense_schur" and desc["reduced_unknowns"] > DENSE_SCHUR_MAX_UNKNOWNS:
            runs[solver] = {"skipped": f"reduced camera system has {desc['reduced_unknowns']} unknowns "
                                       f"> {DENSE_SCHUR_MAX_UNKNOWNS}"}
            print(f"[{name}] {solver:26s} skipped ({runs[solver]['skipped']})", flush=True)
            continue
        if solver == "pycolmap" and desc["min_observations_per_point"] < 2:
            runs[solver] = {"skipped": "COLMAP's bundle adjuster requires every point to have at least 2 "
                                       "observations (Check failed: point3D.track.Length() > 1)"}
            print(f"[{name}] {solver:26s} skipped ({runs[solver]['skipped']})", flush=True)
            continue
        if solver.startswith("raybundle-"):
            spec = {"kind": "raybundle", "linear_solver": solver.removeprefix("raybundle-"),
                    "preload": str(warm_bal) if args.preload_kernels else None}
        else:
            spec = {"kind": solver}
        spec.update(path=str(path), threads=THREADS, max_num_iterations=MAX_NUM_ITERATIONS)
        reps = [run_child(spec, workdir, args.timeout) for _ in range(args.repeat)]
        res = best_result(reps)
        runs[solver] = res
        if "error" in res:
            print(f"[{name}] {solver:26s} ERROR {res['error']}", flush=True)
        else:
            print(f"[{name}] {solver:26s} solve {res['solve_seconds']:8.3f} s  (process "
                  f"{res['process_seconds']:6.2f} s)  cost {res['initial_cost']:.6e} -> {res['final_cost']:.6e}  "
                  f"{res['iterations']:3d} it  {res['peak_mib']:7.1f} MiB", flush=True)
    path.unlink()
    entry = {"name": name, "problem": desc, "runs": runs}
    analyse_problem(entry)
    return entry


def analyse_problem(entry: dict) -> None:
    """Add best cost, times to 1% / 0.1%, per-iteration times, RMS and the consistency checks."""
    desc, runs = entry["problem"], entry["runs"]
    ok = {s: r for s, r in runs.items() if "error" not in r and "skipped" not in r}
    checks: list[str] = []
    finals = {s: r["final_cost"] for s, r in ok.items() if r.get("final_cost") is not None}
    best_solver = min(finals, key=finals.get) if finals else None
    best = finals[best_solver] if best_solver else None
    entry["best_cost"], entry["best_solver"] = best, best_solver
    m = desc["observations"]
    for r in ok.values():
        r["seconds_per_iteration"] = r["solve_seconds"] / r["iterations"] if r["iterations"] else None
        fc = r["final_cost"]
        r["final_rms_px"] = math.sqrt(2.0 * fc / m) if fc is not None and m else None
        r["time_to"] = {k: (time_to_within(r["history"], best, tol) if best is not None else None)
                        for k, tol in TOLERANCES.items()}
        if best is not None and fc is not None:
            r["final_cost_above_best"] = (fc - best) / best if best > 0 else fc - best

    # Initial costs: every solver against raybundle's and against the BAL formula on the shared file.
    reference = desc["initial_cost_bal_formula"]
    zero_residual = best is not None and best <= ZERO_RESIDUAL_RTOL * reference
    ray = [r for s, r in ok.items() if s.startswith("raybundle-")]
    ray_initial = ray[0]["initial_cost"] if ray else None
    for s, r in ok.items():
        for what, ref in (("BAL formula", reference), ("raybundle", ray_initial)):
            if ref is None:
                continue
            rel = abs(r["initial_cost"] - ref) / max(abs(ref), 1e-300)
            if not rel <= INITIAL_COST_RTOL:
                checks.append(f"MISMATCH: {s} initial cost {r['initial_cost']:.9e} vs {what} {ref:.9e} "
                              f"(rel. {rel:.2e} > {INITIAL_COST_RTOL:g})")
        fb = r.get("final_cost_bal_formula")
        if fb is not None and r["final_cost"] is not None:
            # Relative to the cost, plus round-off of the residuals at the scale of the initial cost.
            if abs(fb - r["final_cost"]) > 1e-8 * abs(fb) + 1e-12 * reference:
                checks.append(f"MISMATCH: {s} reported final cost {r['final_cost']:.9e} != BAL formula of its "
                              f"result {fb:.9e}")
        if r.get("numba_cache_misses"):
            checks.append(f"NOTE: {s} compiled {r['numba_cache_misses']} numba kernel(s) during its timed solve")
        busy = r.get("other_cpu_fraction")
        if busy is not None and busy > OTHER_LOAD_WARN:
            checks.append(f"NOTE: {s} ran while other processes used {100 * busy:.0f}% of the machine's CPU: its "
                          "timings are disturbed")
        hwm = r.get("vmhwm_mib")
        if hwm is not None and r["peak_mib"] > hwm + 16.0:
            checks.append(f"NOTE: {s} ru_maxrss {r['peak_mib']:.0f} MiB exceeds its VmHWM {hwm:.0f} MiB: part of "
                          "its peak was inherited from the parent process")
    for s, r in runs.items():
        if "error" in r:
            checks.append(f"ERROR: {s}: {r['error']}")
    if zero_residual:
        checks.append(f"NOTE: zero-residual problem (best cost {best:.3g} vs initial {reference:.3g}): the "
                      "relative 1% / 0.1% thresholds mean 'down to round-off', so times to them say little")
        for s, r in ok.items():
            if r["final_cost"] is not None and r["final_cost"] > ZERO_RESIDUAL_RTOL * reference:
                checks.append(f"{s} stopped at cost {r['final_cost']:.3g}, short of the zero residual "
                              f"({r['termination']})")
    elif best is not None:
        for s, r in ok.items():
            gap = r.get("final_cost_above_best")
            if gap is not None and gap > TOLERANCES["0.1%"]:
                checks.append(f"final cost of {s} is {100 * gap:.3g}% above the best ({best_solver}, "
                              f"{best:.6e}): {r['termination']}")
    entry["checks"] = checks
    entry["initial_costs_agree"] = not any(c.startswith("MISMATCH: ") and "initial" in c for c in checks)

    # raybundle vs peers.
    fastest = None
    candidates = {s: r for s, r in ok.items() if s.startswith("raybundle-")}
    reached = {s: r["time_to"]["0.1%"] for s, r in candidates.items() if r["time_to"]["0.1%"] is not None}
    if reached:
        fastest = min(reached, key=reached.get)
    elif candidates:
        fastest = min(candidates, key=lambda s: candidates[s]["solve_seconds"])
    entry["raybundle_fastest"] = fastest
    ratios = {}
    for s, r in candidates.items():
        row = {}
        for peer in ("pycolmap", "scipy"):
            p = ok.get(peer)
            if p is None:
                continue
            row[peer] = {
                "time_to_0.1%": _ratio(r["time_to"]["0.1%"], p["time_to"]["0.1%"]),
                "seconds_per_iteration": _ratio(r["seconds_per_iteration"], p["seconds_per_iteration"]),
                "solve_seconds": _ratio(r["solve_seconds"], p["solve_seconds"]),
                "peak_mib": _ratio(r["peak_mib"], p["peak_mib"]),
            }
        ratios[s] = row
    entry["ratios"] = ratios


def run_startup(timeout: float) -> dict:
    exe = Path(sys.executable).parent / "raybundle"
    cmd = [str(exe), "ba", str(bal_file("dubrovnik-3-7")), "--max-iterations", "1", "--quiet"]
    if not exe.exists():
        return {"error": f"{exe} not found", "command": cmd}
    times, codes = [], []
    for _ in range(STARTUP_RUNS + 1):
        t = time.perf_counter()
        proc = subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=timeout, check=False)
        times.append(time.perf_counter() - t)
        codes.append(proc.returncode)
    out = {"command": " ".join(cmd), "warm_run_seconds": times[0], "seconds": times[1:], "exit_codes": codes,
           "median_seconds": statistics.median(times[1:]), "max_seconds": max(times[1:]),
           "target_seconds": STARTUP_TARGET_S}
    if any(codes):
        out["error"] = f"exit codes {codes}"
    return out



def environment(workdir: Path, timeout: float) -> dict:
    """Machine, versions (from package metadata; Ceres's from a child process) and thread settings."""
    ceres = run_child({"kind": "versions"}, workdir, timeout).get("ceres")
    env = base_environment(["raybundle", "numpy", "scipy", "numba", "pycolmap"], {"ceres": ceres})
    env.update({"threads": THREADS, "thread_env": THREAD_ENV})
    return env

