"""Bundle adjustment, side by side: raybundle (each linear solver) vs pycolmap/Ceres vs the SciPy Cookbook.

Run ``python benchmarks/bundle_adjustment.py`` (``--quick`` for the small problems only, ``--help`` for the
rest). It writes ``bundle_adjustment.md`` (tables), ``bundle_adjustment.json`` (raw numbers and histories) and
``bundle_adjustment_ladybug.png`` (convergence on ladybug-49) into ``--out`` (default benchmarks/results).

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
import contextlib
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The parent process imports only the standard library until every child has run: on Linux a child's
# ru_maxrss starts at the high-water mark of the process it was forked from (the kernel carries it across
# exec), so a heavy parent would inflate the peak memory of every small child. numpy, raybundle, _peers and
# the peers are imported inside the functions that the children run.

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # _peers, _common

from _common import (  # noqa: E402  (needs the path above)
    _atomic_write_text,
    _pct,
    _ratio,
    base_environment,
    save_figure,
)

# The real data lies beside the checkout (../shared/datasets), as in the tests.
DATASETS = Path(os.environ.get("RAYBUNDLE_DATASETS", REPO.parent / "shared" / "datasets")) / "bal"
THREADS = 2
MAX_NUM_ITERATIONS = 100
CERES_FUNCTION_TOLERANCE = 1e-6  # Ceres's default; raybundle's SolverOptions default is the same
INITIAL_COST_RTOL = 1e-6
DENSE_SCHUR_MAX_UNKNOWNS = 5000  # skip dense_schur when the reduced camera system is larger
BAL_CAMERA_UNKNOWNS = 9  # 6 pose + f, k1, k2 per BAL camera (one camera per image)
TOLERANCES = {"1%": 1e-2, "0.1%": 1e-3}
ZERO_RESIDUAL_RTOL = 1e-9  # best cost below this fraction of the initial cost: a zero-residual problem
OTHER_LOAD_WARN = 0.10  # note runs during which other processes used more than this fraction of the CPUs
STARTUP_RUNS = 5
STARTUP_TARGET_S = 1.5
PLOT_PROBLEM = "ladybug-49"

# name -> BAL file, or synthetic options (ring layout, BAL camera model, seed 0).
BAL_PROBLEMS = {
    "dubrovnik-1-1": "dubrovnik-1-1-pre.txt",
    "dubrovnik-3-7": "dubrovnik-3-7-pre.txt",
    "dubrovnik-3-7-18": "dubrovnik-3-7-18-pre.txt",
    "ladybug-shrink": "ladybug-problem-49-7776-pre-shrink-1800.txt",
    "ladybug-49": "ladybug-problem-49-7776-pre.txt",
}
SYNTHETIC_PROBLEMS = {
    "syn-50": {"num_cameras": 50, "num_points": 5_000},
    "syn-200": {"num_cameras": 200, "num_points": 20_000},
    "syn-1000": {"num_cameras": 1000, "num_points": 100_000},
}
PROBLEMS = [*BAL_PROBLEMS, *SYNTHETIC_PROBLEMS]
QUICK_PROBLEMS = ["dubrovnik-1-1", "dubrovnik-3-7", "dubrovnik-3-7-18", "ladybug-shrink", "syn-50"]
SYNTHETIC_COMMON = {"seed": 0, "layout": "ring", "camera_model": "BAL"}
WARMUP_PROBLEM = {"num_cameras": 6, "num_points": 60, "seed": 1, "layout": "ring", "camera_model": "BAL"}

LINEAR_SOLVERS = ["dense_schur", "sparse_schur", "iterative_schur"]
RAYBUNDLE_SOLVERS = [f"raybundle-{s}" for s in LINEAR_SOLVERS]
SOLVERS = [*RAYBUNDLE_SOLVERS, "pycolmap", "scipy"]
SOLVER_LABELS = {
    "raybundle-dense_schur": "raybundle dense_schur",
    "raybundle-sparse_schur": "raybundle sparse_schur",
    "raybundle-iterative_schur": "raybundle iterative_schur",
    "pycolmap": "pycolmap/Ceres sparse Schur",
    "scipy": "SciPy Cookbook (trf + lsmr)",
}
THREAD_ENV = {name: str(THREADS) for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------


def _peak_mib() -> float:
    """Peak resident set size of this process, MiB: ``getrusage(RUSAGE_SELF).ru_maxrss`` (KiB on Linux)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def _vmhwm_mib() -> float | None:
    """Linux's per-address-space high-water mark (VmHWM), MiB; unlike ru_maxrss it starts afresh at exec."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return None


def _clean(obj):
    """JSON-safe copy: numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    np = sys.modules.get("numpy")  # only children hold numpy objects
    if np is not None and isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _columnar(obj):
    """Copy of the report with each ``history`` (a list of records) stored as columns, to keep the JSON small."""
    if isinstance(obj, dict):
        out = {k: _columnar(v) for k, v in obj.items() if k != "history"}
        if isinstance(obj.get("history"), list):
            keys = list(dict.fromkeys(k for h in obj["history"] for k in h))
            out["history"] = {k: [h.get(k) for h in obj["history"]] for k in keys}
        return out
    if isinstance(obj, list):
        return [_columnar(v) for v in obj]
    return obj


_NUMBER_LIST = re.compile(r"\[\s*\n\s*((?:[-+0-9.eEnul]+,\s*\n\s*)*[-+0-9.eEnul]+)\s*\n\s*\]")


def _dump_json(report: dict) -> str:
    """The report as indented JSON, histories as columns and lists of numbers on one line."""
    text = json.dumps(_clean(_columnar(report)), indent=1)
    return _NUMBER_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text) + "\n"


def write_bal_arrays(path: Path, cameras, points, cam_idx, pt_idx, xy) -> None:
    """Write BAL-convention arrays as a BAL text file with round-trip (17 significant digit) precision."""
    import numpy as np

    lines = [f"{len(cameras)} {len(points)} {len(cam_idx)}\n"]
    lines.extend(
        f"{c} {p} {x:.17g} {y:.17g}\n"
        for c, p, x, y in zip(cam_idx.tolist(), pt_idx.tolist(), xy[:, 0].tolist(), xy[:, 1].tolist(),
                              strict=True)
    )
    lines.extend(f"{v:.17g}\n" for v in np.asarray(cameras, dtype=np.float64).ravel().tolist())
    lines.extend(f"{v:.17g}\n" for v in np.asarray(points, dtype=np.float64).ravel().tolist())
    _atomic_write_text(path, "".join(lines))


def front_problem(cameras, points, cam_idx, pt_idx, xy) -> tuple[tuple, dict]:
    """Keep the observations in front of their camera (BAL: P_z < 0); drop and re-index unobserved points/cameras."""
    import _peers
    import numpy as np

    keep = _peers.front_mask(cameras, points, cam_idx, pt_idx)
    cam_idx, pt_idx, xy = cam_idx[keep], pt_idx[keep], xy[keep]
    used_cams, new_cam = np.unique(cam_idx, return_inverse=True)
    used_pts, new_pt = np.unique(pt_idx, return_inverse=True)
    info = {
        "raw_cameras": len(cameras), "raw_points": len(points), "raw_observations": int(keep.size),
        "dropped_observations": int(keep.size - keep.sum()),
        "dropped_points": len(points) - used_pts.size,
        "dropped_cameras": len(cameras) - used_cams.size,
        "min_observations_per_point": int(np.bincount(new_pt).min()) if new_pt.size else 0,
    }
    arrays = (cameras[used_cams], points[used_pts], new_cam.astype(np.int64), new_pt.astype(np.int64), xy)
    return arrays, info


def synthetic_bal_arrays(opts: dict, workdir: Path) -> tuple:
    """A seeded synthetic scene as BAL arrays (written with raybundle.write_bal, read with _peers.read_bal)."""
    import _peers

    import raybundle
    from raybundle.synthetic.bundle import make_problem

    scene = make_problem(**opts)
    raw = workdir / "synthetic-raw.txt"
    raybundle.write_bal(raw, scene.problem)
    arrays = _peers.read_bal(raw)
    raw.unlink()
    return arrays


def time_to_within(history: list[dict], best: float, rtol: float) -> float | None:
    """Elapsed seconds of the first history point with cost ≤ best·(1 + rtol); None if never."""
    for h in history:
        if h["cost"] is not None and h["cost"] <= best * (1.0 + rtol):
            return float(h["elapsed_seconds"])
    return None


# ---------------------------------------------------------------------------
# Child processes: one solve each
# ---------------------------------------------------------------------------


def _numba_cache_stats() -> tuple[int, int]:
    """Total (cache hits, cache misses) over raybundle's numba dispatchers loaded so far."""
    from numba.core.registry import CPUDispatcher

    hits = misses = 0
    seen = set()
    for name, mod in list(sys.modules.items()):
        if not name.startswith("raybundle") or mod is None:
            continue
        for value in vars(mod).values():
            if isinstance(value, CPUDispatcher) and id(value) not in seen:
                seen.add(id(value))
                stats = value.stats
                hits += sum(stats.cache_hits.values())
                misses += sum(stats.cache_misses.values())
    return hits, misses


def _raybundle_options(linear_solver: str, max_iterations: int, threads: int):
    from raybundle import SolverOptions

    return SolverOptions(linear_solver_type=linear_solver, max_num_iterations=max_iterations, num_threads=threads)


def _raybundle_to_bal(problem):
    """Cameras (C, 9) of a raybundle BAL problem in BAL convention (the inverse of read_bal's conversion)."""
    import numpy as np

    from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix

    flip = np.array([1.0, -1.0, -1.0])
    c = problem.num_cameras
    pose = np.asarray(problem.cam_from_world, dtype=np.float64).reshape(c, 6)
    r_bal = rotvec_to_matrix(pose[:, :3]).reshape(c, 3, 3) * flip[:, None]
    params = np.array([cam.params for cam in problem.cameras], dtype=np.float64).reshape(c, 3)
    return np.hstack([matrix_to_rotvec(r_bal).reshape(c, 3), pose[:, 3:6] * flip, params])


def _child_raybundle(spec: dict) -> dict:
    import _peers

    import raybundle

    problem = raybundle.read_bal(spec["path"])
    baseline_mib = _peak_mib()
    preload_seconds = None
    if spec.get("preload"):
        t = time.perf_counter()
        raybundle.bundle_adjust(raybundle.read_bal(spec["preload"]),
                                options=_raybundle_options(spec["linear_solver"], 3, spec["threads"]))
        preload_seconds = time.perf_counter() - t
    hits0, misses0 = _numba_cache_stats()
    options = _raybundle_options(spec["linear_solver"], spec["max_num_iterations"], spec["threads"])
    t0 = time.perf_counter()
    summary = raybundle.bundle_adjust(problem, options=options)
    solve_seconds = time.perf_counter() - t0
    peak = _peak_mib()
    hits, misses = _numba_cache_stats()

    peak_hwm = _vmhwm_mib()
    _, _, cam_idx, pt_idx, xy = _peers.read_bal(spec["path"])
    final_bal = _peers.bal_cost(_raybundle_to_bal(problem), problem.points, cam_idx, pt_idx, xy)
    history = [{"iteration": r.iteration, "cost": r.cost, "elapsed_seconds": r.elapsed_seconds}
               for r in summary.iterations if r.step_is_successful]
    return {
        "initial_cost": summary.initial_cost,
        "final_cost": summary.final_cost,
        "final_cost_bal_formula": final_bal,
        "final_rms_px_reported": summary.final_rms_px,
        "iterations": summary.num_iterations,
        "num_successful_steps": sum(r.step_is_successful for r in summary.iterations[1:]),
        "solve_seconds": solve_seconds,
        "solver_total_seconds": summary.total_seconds,
        "time_breakdown": vars(summary.times),
        "history": history,
        "termination": f"{summary.termination.value}: {summary.message}",
        "linear_solver_type_used": summary.linear_solver_type,
        "peak_mib": peak,
        "vmhwm_mib": peak_hwm,
        "baseline_mib": baseline_mib,
        "preload_seconds": preload_seconds,
        "numba_cache_hits": hits - hits0,
        "numba_cache_misses": misses - misses0,
    }


def _peer_result(res: dict, peak: float, baseline: float, iterations: int) -> dict:
    out = {k: v for k, v in res.items() if k not in ("cameras", "points", "ceres_iterations")}
    out.update(iterations=iterations, peak_mib=peak, vmhwm_mib=_vmhwm_mib(), baseline_mib=baseline)
    return out


def _child_pycolmap(spec: dict) -> dict:
    import _peers

    arrays = _peers.read_bal(spec["path"])
    import pycolmap  # noqa: F401  (imported before the baseline, as raybundle is)

    baseline = _peak_mib()
    res = _peers.run_pycolmap(*arrays, threads=spec["threads"], max_num_iterations=spec["max_num_iterations"],
                              function_tolerance=CERES_FUNCTION_TOLERANCE)
    peak = _peak_mib()
    out = _peer_result(res, peak, baseline, res["iterations"])
    out["final_cost_bal_formula"] = res["final_cost"]  # run_pycolmap's final_cost is bal_cost of its result
    return out


def _child_scipy(spec: dict) -> dict:
    import _peers

    arrays = _peers.read_bal(spec["path"])
    baseline = _peak_mib()
    res = _peers.run_scipy(*arrays)
    peak = _peak_mib()
    # Trust-region trial steps, as for the other solvers (nfev counts the start point too).
    out = _peer_result(res, peak, baseline, max(res["nfev"] - 1, 0))
    _, _, cam_idx, pt_idx, xy = arrays
    out["final_cost_bal_formula"] = _peers.bal_cost(res["cameras"], res["points"], cam_idx, pt_idx, xy)
    return out


def _child_build(spec: dict) -> dict:
    """Write the front problem of ``spec["name"]`` (a problem name or the warm-up scene) to ``spec["path"]``."""
    import _peers

    name, workdir = spec["name"], Path(spec["path"]).parent
    if name in BAL_PROBLEMS:
        source = DATASETS / BAL_PROBLEMS[name]
        arrays = _peers.read_bal(source)
        desc = {"source": str(source)}
    else:
        opts = WARMUP_PROBLEM if name == "warm-up" else {**SYNTHETIC_PROBLEMS[name], **SYNTHETIC_COMMON}
        arrays = synthetic_bal_arrays(opts, workdir)
        desc = {"source": "raybundle.synthetic.make_problem", "synthetic_options": opts}
    front, info = front_problem(*arrays)
    write_bal_arrays(Path(spec["path"]), *front)
    check = _peers.read_bal(spec["path"])  # exactly what every solver reads
    cameras, points, cam_idx, _, _ = check
    desc.update(info)
    desc.update(
        cameras=len(cameras), points=len(points), observations=int(cam_idx.size),
        reduced_unknowns=BAL_CAMERA_UNKNOWNS * len(cameras),
        initial_cost_bal_formula=_peers.bal_cost(*check),
    )
    return desc


def _child_versions(spec: dict) -> dict:
    import pycolmap

    return {"ceres": getattr(pycolmap, "__ceres_version__", None)}


def _child_warmup(spec: dict) -> dict:
    """Solve the tiny problem with each linear solver (compiles into numba's cache if it is stale)."""
    import raybundle

    out = {}
    for ls in LINEAR_SOLVERS:
        t = time.perf_counter()
        raybundle.bundle_adjust(raybundle.read_bal(spec["path"]), options=_raybundle_options(ls, 5, spec["threads"]))
        out[ls] = time.perf_counter() - t
    hits, misses = _numba_cache_stats()
    return {"seconds": out, "numba_cache_hits": hits, "numba_cache_misses": misses}


def _child_probe(spec: dict) -> dict:
    """With a warm cache, in a fresh process: the first solve of the tiny problem (loads the kernels) vs the second."""
    import raybundle

    times = []
    for _ in range(2):
        t = time.perf_counter()
        raybundle.bundle_adjust(raybundle.read_bal(spec["path"]),
                                options=_raybundle_options(spec["linear_solver"], 5, spec["threads"]))
        times.append(time.perf_counter() - t)
    hits, misses = _numba_cache_stats()
    return {"first": times[0], "second": times[1], "load": times[0] - times[1],
            "numba_cache_hits": hits, "numba_cache_misses": misses}


CHILDREN = {
    "raybundle": _child_raybundle,
    "pycolmap": _child_pycolmap,
    "scipy": _child_scipy,
    "warmup": _child_warmup,
    "probe": _child_probe,
    "build": _child_build,
    "versions": _child_versions,
}


def child_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    result = CHILDREN[spec["kind"]](spec)
    _atomic_write_text(Path(spec["out"]), json.dumps(_clean(result)))
    return 0


# ---------------------------------------------------------------------------
# Parent: problems, runs, report
# ---------------------------------------------------------------------------


def child_env() -> dict:
    env = dict(os.environ)
    env.update(THREAD_ENV)
    return env


def _cpu_busy_seconds() -> float | None:
    """CPU seconds spent by the whole machine (all cores, all processes) since boot, from /proc/stat."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    return None


def _children_cpu_seconds() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_child(spec: dict, workdir: Path, timeout: float) -> dict:
    """Run one child process; returns its result plus ``process_seconds``, or ``{"error": ...}``.

    Also ``other_cpu_fraction``: CPU time that other processes on the machine used while the child ran, as a
    fraction of all cores (0 on an idle machine; a sign of disturbed timings when large).
    """
    tag = f"{spec['kind']}-{os.getpid()}-{time.monotonic_ns()}"
    spec = {**spec, "out": str(workdir / f"{tag}.result.json")}
    spec_path = workdir / f"{tag}.spec.json"
    spec_path.write_text(json.dumps(spec))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(spec_path)]
    busy0, own0 = _cpu_busy_seconds(), _children_cpu_seconds()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s", "process_seconds": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    busy1, own1 = _cpu_busy_seconds(), _children_cpu_seconds()
    other = None
    if busy0 is not None and busy1 is not None and wall > 0:
        other = max(0.0, (busy1 - busy0) - (own1 - own0)) / (wall * (os.cpu_count() or 1))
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
    cmd = [str(exe), "ba", str(DATASETS / BAL_PROBLEMS["dubrovnik-3-7"]), "--max-iterations", "1", "--quiet"]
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


# ---------------------------------------------------------------------------
# Environment description
# ---------------------------------------------------------------------------


def environment(workdir: Path, timeout: float) -> dict:
    """Machine, versions (from package metadata; Ceres's from a child process) and thread settings."""
    ceres = run_child({"kind": "versions"}, workdir, timeout).get("ceres")
    env = base_environment(["raybundle", "numpy", "scipy", "numba", "pycolmap"], {"ceres": ceres})
    env.update({"threads": THREADS, "thread_env": THREAD_ENV})
    return env


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


def _f(x, spec: str = ".3f", none: str = "—") -> str:
    return none if x is None else format(x, spec)


def _secs(x) -> str:
    if x is None:
        return "—"
    return f"{x:.3f}" if x < 100 else f"{x:.1f}"


def _rat(x) -> str:
    if x is None:
        return "—"
    return f"{x:.3f}×" if x < 0.1 else f"{x:.2f}×"


def _md(text: str, limit: int = 80) -> str:
    text = " ".join(str(text).split())
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return text.replace("|", "\\|")


def _each_solver(entry: dict, peer: str, key: str) -> str:
    """'; each linear solver: dense_schur 1.2×, ...' for one ratio of the raybundle runs to ``peer``."""
    parts = [f"{s.removeprefix('raybundle-')} {_rat(row.get(peer, {}).get(key))}"
             for s, row in entry["ratios"].items()]
    return f"; each linear solver: {', '.join(parts)}" if parts else ""


def _targets(entries: dict, startup: dict | None = None) -> list[dict]:
    """The performance targets, each with met / not met / not evaluated and its numbers."""
    out = []

    def add(name, met, detail):
        out.append({"target": name, "status": {True: "met", False: "not met", None: "not evaluated"}[met],
                    "detail": detail})

    lady = entries.get("ladybug-49")
    if lady is None:
        for name in ("ladybug-49: time to 0.1% ≤ 0.5× pycolmap's", "ladybug-49: ≥ 20× faster than SciPy to 0.1%",
                     "ladybug-49: time per iteration ≤ 0.5× Ceres's"):
            add(name, None, "ladybug-49 was not run")
    else:
        runs, fast = lady["runs"], lady.get("raybundle_fastest")
        r = runs.get(fast) if fast else None
        p, s = runs.get("pycolmap"), runs.get("scipy")
        ok = (lambda x: x is not None and "error" not in x and "skipped" not in x)  # noqa: E731
        if not (ok(r) and ok(p)):
            add("ladybug-49: time to 0.1% ≤ 0.5× pycolmap's", None, "raybundle or pycolmap missing")
            add("ladybug-49: time per iteration ≤ 0.5× Ceres's", None, "raybundle or pycolmap missing")
        else:
            rt, pt = r["time_to"]["0.1%"], p["time_to"]["0.1%"]
            bound = ""
            if pt is None:
                pt, bound = p["solve_seconds"], " (pycolmap never reached 0.1%; its whole solve time is used)"
            met = rt is not None and rt <= 0.5 * pt
            add("ladybug-49: time to 0.1% ≤ 0.5× pycolmap's", met,
                f"{fast}: {_secs(rt)} s vs pycolmap {_secs(pt)} s = {_rat(_ratio(rt, pt))}{bound}"
                f"{_each_solver(lady, 'pycolmap', 'time_to_0.1%')}")
            ri, pi = r["seconds_per_iteration"], p["seconds_per_iteration"]
            met = ri is not None and pi is not None and ri <= 0.5 * pi
            add("ladybug-49: time per iteration ≤ 0.5× Ceres's", met,
                f"{fast}: {_f(ri, '.4f')} s/it vs pycolmap/Ceres {_f(pi, '.4f')} s/it = {_rat(_ratio(ri, pi))} "
                f"(solve seconds / trust-region iterations){_each_solver(lady, 'pycolmap', 'seconds_per_iteration')}")
        if not (ok(r) and ok(s)):
            add("ladybug-49: ≥ 20× faster than SciPy to 0.1%", None, "raybundle or SciPy missing")
        else:
            rt, st = r["time_to"]["0.1%"], s["time_to"]["0.1%"]
            bound = ""
            if st is None:
                st = s["solve_seconds"]
                bound = (" (SciPy never reached 0.1% of the best cost; its whole solve time is used, "
                         "a lower bound on its time to 0.1%)")
            speedup = st / rt if rt else None
            met = speedup is not None and speedup >= 20.0
            add("ladybug-49: ≥ 20× faster than SciPy to 0.1%", met,
                f"{fast}: {_secs(rt)} s vs SciPy {_secs(st)} s: {_f(speedup, '.1f')}× faster{bound}"
                f"{_each_solver(lady, 'scipy', 'time_to_0.1%')} (raybundle / SciPy)")

    syn = entries.get("syn-1000")
    if syn is None:
        add("syn-1000: peak memory < 4 GiB", None, "syn-1000 was not run")
        add("syn-1000: total time ≤ 1.0× pycolmap's", None, "syn-1000 was not run")
    else:
        runs, fast = syn["runs"], syn.get("raybundle_fastest")
        r, p = runs.get(fast) if fast else None, runs.get("pycolmap")
        others = ", ".join(f"{s} {v['peak_mib']:.0f} MiB" for s, v in runs.items()
                           if s.startswith("raybundle-") and "peak_mib" in v)
        if r is None or "error" in r:
            add("syn-1000: peak memory < 4 GiB", None, "no raybundle result")
            add("syn-1000: total time ≤ 1.0× pycolmap's", None, "no raybundle result")
        else:
            add("syn-1000: peak memory < 4 GiB", r["peak_mib"] < 4096,
                f"{fast}: {r['peak_mib']:.0f} MiB (all raybundle runs: {others})")
            if p is None or "error" in p:
                add("syn-1000: total time ≤ 1.0× pycolmap's", None, "no pycolmap result")
            else:
                rs, ps = r["solve_seconds"], p["solve_seconds"]
                add("syn-1000: total time ≤ 1.0× pycolmap's", rs <= ps,
                    f"{fast}: {_secs(rs)} s vs pycolmap {_secs(ps)} s = {_rat(_ratio(rs, ps))} (solve seconds)"
                    f"{_each_solver(syn, 'pycolmap', 'solve_seconds')}")

    name = f"start-up: `raybundle ba … --max-iterations 1` ≤ {STARTUP_TARGET_S:g} s"
    if startup is None or "median_seconds" not in startup:
        add(name, None, "not measured" if startup is None else f"failed: {startup.get('error')}")
    else:
        add(name, startup["median_seconds"] <= STARTUP_TARGET_S,
            f"median {startup['median_seconds']:.3f} s, max {startup['max_seconds']:.3f} s over {STARTUP_RUNS} runs")
    return out


def render_markdown(report: dict) -> str:
    env, cfg = report["environment"], report["config"]
    v = env["versions"]
    warm = report.get("warmup", {})
    probe = report.get("kernel_load_probe", {})
    lines = [
        "# Bundle adjustment: raybundle vs pycolmap (Ceres) vs the SciPy Cookbook",
        "",
        f"- **Date**: {env['date']}" + (" — **quick run** (small problems only)" if cfg["quick"] else "")
        + ("" if cfg["quick"] or cfg["problems"] == PROBLEMS else f" — problems: {', '.join(cfg['problems'])}")
        + ("" if cfg["solvers"] == SOLVERS else f" — solvers: {', '.join(cfg['solvers'])}"),
        f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, "
        f"{_f(env['memory_gib'], '.0f')} GiB RAM, {env['os']}; load average at start "
        f"{', '.join(f'{x:.2f}' for x in env['load_average'] or [])}",
        f"- **Versions**: raybundle {v['raybundle']} (git {env['git_commit']}"
        f"{', with uncommitted changes' if env['git_dirty'] else ''}), Python {env['python']}, numpy {v['numpy']}, "
        f"scipy {v['scipy']}, numba {v['numba']}, pycolmap {v['pycolmap']} (Ceres {v['ceres']})",
        f"- **Threads**: {env['threads']} for every solver (raybundle `num_threads=2` for numba, Ceres "
        f"`num_threads=2`; {', '.join(sorted(THREAD_ENV))}={THREADS} in every child process).",
        "- **Objective**: the same for all solvers, 0.5·Σ‖r‖² over the observations, BAL camera model "
        "(f, k1, k2 per camera, principal point 0), no robust loss; all cameras, intrinsics and points variable, "
        "no gauge fixed.",
        "- **Cheirality**: pycolmap gives a point behind its camera a zero residual, so every problem is first "
        "reduced to its *front* observations (BAL convention P_z < 0, i.e. raybundle's z > 0); points (and "
        "cameras) left without observations are dropped and re-indexed. This front problem is written once to a "
        "temporary BAL file that every solver reads. The initial costs agree to "
        f"{INITIAL_COST_RTOL:g} (relative) between raybundle, each peer and the BAL formula "
        + ("(checked: all agree)." if all(e["initial_costs_agree"] for e in report["problems"])
           else "(**checked: MISMATCH, see the notes**)."),
        f"- **Stopping rules**: raybundle `max_num_iterations={MAX_NUM_ITERATIONS}`, other options default "
        "(function_tolerance 1e-6, gradient_tolerance 1e-10, parameter_tolerance 1e-8). pycolmap/Ceres "
        f"SPARSE_SCHUR, `max_num_iterations={MAX_NUM_ITERATIONS}`, `function_tolerance={CERES_FUNCTION_TOLERANCE:g}` "
        "(Ceres's default, the same rule as raybundle's; pycolmap's gradient_tolerance 1e-4, parameter_tolerance "
        "0). SciPy as in the Cookbook: `least_squares(method='trf', tr_solver='lsmr', x_scale='jac', ftol=1e-4)`, "
        "2-point finite-difference Jacobian with the Cookbook's sparsity pattern.",
        f"- **dense_schur** is skipped when the reduced camera system has more than {DENSE_SCHUR_MAX_UNKNOWNS} "
        f"unknowns ({BAL_CAMERA_UNKNOWNS} per camera).",
        "- **Process**: each (problem, solver) runs alone in a fresh child process, one after another; "
        + (f"each result is the median of {cfg['repeat']} runs by solve time. " if cfg["repeat"] > 1
           else "one run each (not a median; expect a few % of noise on this shared machine). "),
        "- **Columns**: *iters* = trust-region iterations (trial steps, accepted or not; SciPy: residual "
        "evaluations − 1); *solve s* = wall time of the solve call (raybundle `bundle_adjust`; pycolmap building "
        "the Ceres problem + `solve()`, without converting the problem to a Reconstruction; SciPy `least_squares`); "
        "*s/iter* = solve s / iters; *t→1%*, *t→0.1%* = seconds from the start of the solve until the accepted "
        "cost is within 1% / 0.1% of the best final cost any solver reached on that problem (from each history; "
        "— if never); *process s* = wall time of the whole child process (interpreter start, imports, reading "
        "the file, solve, checks); *peak MiB* = `ru_maxrss` of the child (imports and reading the BAL text "
        "included; *base MiB* = the high-water mark after imports and reading the problem, before solving; "
        "Linux carries the parent's high-water mark into a child's ru_maxrss, so the parent holds only the "
        "standard library, "
        f"{_f(cfg.get('parent_peak_mib_before_children'), '.0f')} MiB); "
        "*other load* = CPU time used by other processes on the machine while the child ran, as a share of "
        "all cores (timings with a large share are disturbed); "
        "RMS = √(2·cost / observations) px.",
    ]
    if warm:
        w = warm.get("seconds", {})
        lines.append(
            f"- **Warm-up**: one child solved a tiny synthetic problem ({WARMUP_PROBLEM['num_cameras']} cameras, "
            f"{WARMUP_PROBLEM['num_points']} points) with each linear solver before the timed runs, "
            f"{_secs(warm.get('process_seconds'))} s in all ("
            + ", ".join(f"{k} {_secs(x)} s" for k, x in w.items())
            + f"; {warm.get('numba_cache_misses', '?')} numba kernel(s) compiled, not counted in any timing)."
        )
    if probe:
        loads = ", ".join(f"{k} {max(x['load'], 0.0):.2f} s" for k, x in probe.items() if "load" in x)
        lines.append(
            "- **numba cache load**: with a warm cache, the first solve in a fresh process loads raybundle's "
            f"kernels from numba's cache: {loads} (first minus second solve of the tiny problem, one fresh "
            "process per linear solver). "
            + ("This is *excluded* from raybundle's solve times here (`--preload-kernels`: each child first solves "
               "the tiny problem)." if cfg["preload_kernels"] else
               "This is *included* in raybundle's solve s, t→1% and t→0.1% (as Ceres's library loading is not: it "
               "happens at import); `--preload-kernels` excludes it.")
        )
    lines.append("")

    for e in report["problems"]:
        d = e["problem"]
        lines += [
            f"## {e['name']}",
            "",
            f"{d['cameras']} cameras, {d['points']:,} points, {d['observations']:,} observations (front; the source "
            f"had {d['raw_cameras']} / {d['raw_points']:,} / {d['raw_observations']:,}: dropped "
            f"{d['dropped_observations']} observations behind their camera, {d['dropped_points']} points and "
            f"{d['dropped_cameras']} cameras left without observations). Reduced camera system "
            f"{d['reduced_unknowns']:,} unknowns. Best final cost {_f(e['best_cost'], '.6e')} "
            f"({SOLVER_LABELS.get(e['best_solver'], e['best_solver'])}).",
            "",
            "| solver | initial cost | final cost | RMS px | iters | solve s | s/iter | t→1% | t→0.1% | process s | "
            "peak MiB | base MiB | other load | termination |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for s, r in e["runs"].items():
            label = SOLVER_LABELS.get(s, s)
            if "skipped" in r:
                lines.append(f"| {label} | skipped: {_md(r['skipped'])} |" + " |" * 12)
                continue
            if "error" in r:
                lines.append(f"| {label} | **error**: {_md(r['error'], 120)} |" + " |" * 12)
                continue
            lines.append(
                f"| {label} | {r['initial_cost']:.6e} | {r['final_cost']:.6e} | {_f(r['final_rms_px'], '.4f')} | "
                f"{r['iterations']} | {_secs(r['solve_seconds'])} | {_f(r['seconds_per_iteration'], '.4f')} | "
                f"{_secs(r['time_to']['1%'])} | {_secs(r['time_to']['0.1%'])} | {_secs(r['process_seconds'])} | "
                f"{r['peak_mib']:.0f} | {_f(r.get('baseline_mib'), '.0f')} | {_pct(r.get('other_cpu_fraction'))} | "
                f"{_md(r['termination'])} |"
            )
        lines.append("")

    lines += [
        "## raybundle / peer ratios",
        "",
        "Below 1× means raybundle is faster or smaller. For each problem the first row is raybundle's fastest "
        "linear solver by time to 0.1% (marked ★); the other linear solvers follow. A time-to-0.1% ratio is — when "
        "either side never got within 0.1% of the best cost.",
        "",
        "| problem | raybundle solver | t→0.1% / pycolmap | t→0.1% / SciPy | s/iter / pycolmap | s/iter / SciPy | "
        "solve s / pycolmap | solve s / SciPy | peak MiB / pycolmap | peak MiB / SciPy |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for e in report["problems"]:
        fast = e.get("raybundle_fastest")
        order = sorted(e["ratios"], key=lambda s: (s != fast, SOLVERS.index(s)))
        for s in order:
            row = e["ratios"][s]
            cells = []
            for key in ("time_to_0.1%", "seconds_per_iteration", "solve_seconds", "peak_mib"):
                for peer in ("pycolmap", "scipy"):
                    cells.append(_rat(row.get(peer, {}).get(key)))
            star = " ★" if s == fast else ""
            lines.append(f"| {e['name']} | {s.removeprefix('raybundle-')}{star} | " + " | ".join(cells) + " |")
    lines.append("")

    lines += ["## Targets", "", "| target | status | numbers |", "|---|---|---|"]
    for t in report["targets"]:
        status = {"met": "**met**", "not met": "**not met**"}.get(t["status"], t["status"])
        lines.append(f"| {t['target']} | {status} | {_md(t['detail'], 400)} |")
    lines.append("")

    st = report.get("startup")
    lines += ["## Start-up", ""]
    if st is None:
        lines.append("Not measured (`--no-startup`).")
    elif "median_seconds" not in st:
        lines.append(f"Failed: {st.get('error')}")
    else:
        met = st["median_seconds"] <= st["target_seconds"]
        lines.append(
            f"`{st['command']}` ({THREADS}-thread environment), {STARTUP_RUNS} runs after one warm run: median "
            f"{st['median_seconds']:.3f} s, max {st['max_seconds']:.3f} s (warm run {st['warm_run_seconds']:.3f} s). "
            f"Target median ≤ {st['target_seconds']:g} s: **{'met' if met else 'not met'}**."
            + (f" Error: {st['error']}" if "error" in st else "")
        )
    lines.append("")

    notes = [f"{e['name']}: {c}" for e in report["problems"] for c in e["checks"]]
    lines += ["## Notes", ""]
    lines += [f"- {_md(n, 400)}" for n in notes] or ["- None."]
    lines.append("")
    return "\n".join(lines)


def plot_convergence(entry: dict, path: Path) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    best = entry["best_cost"]
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    for s, r in entry["runs"].items():
        if "history" not in r or not r["history"]:
            continue
        # Accepted points, then the final cost held until the solve returned.
        t = np.array([h["elapsed_seconds"] for h in r["history"]] + [r["solve_seconds"]])
        gap = np.array([h["cost"] for h in r["history"]] + [r["history"][-1]["cost"]]) - best
        keep = gap > 0  # the solver that found the best cost ends at zero, which a log axis cannot show
        label = SOLVER_LABELS.get(s, s) + ("" if keep.all() else " (reaches the best)")
        ax.step(t[keep], gap[keep], where="post", marker=".", label=label)
    for k, tol in TOLERANCES.items():
        ax.axhline(tol * best, color="grey", linestyle="--", linewidth=0.8)
        ax.annotate(f"{k} of best", (ax.get_xlim()[1], tol * best), ha="right", va="bottom", fontsize=8,
                    color="grey")
    ax.set_yscale("log")
    ax.set_xlabel("seconds since the start of the solve")
    ax.set_ylabel("cost − best cost")
    d = entry["problem"]
    ax.set_title(f"{entry['name']} (front: {d['cameras']} cameras, {d['points']:,} points, "
                 f"{d['observations']:,} observations); best {best:.6e}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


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

    md = render_markdown(report)
    _atomic_write_text(out_dir / "bundle_adjustment.json", _dump_json(report))
    _atomic_write_text(out_dir / "bundle_adjustment.md", md)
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
