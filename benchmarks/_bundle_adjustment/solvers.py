"""The child processes: one solve (or one build, warm-up or probe) each, in a fresh interpreter.

``bundle_adjustment.py --child SPEC`` runs ``child_main``: the spec (JSON) names the kind of child and its
problem file; the result is written as JSON beside it. Everything beyond the standard library is imported inside
the functions, so that each child imports only what it uses before its memory baseline is taken.
"""

from __future__ import annotations

import contextlib
import json
import resource
import sys
import time
from pathlib import Path

from _common import clean_json

from .config import CERES_FUNCTION_TOLERANCE, LINEAR_SOLVERS
from .problems import build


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
    "build": build,
    "versions": _child_versions,
}


def child_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    result = CHILDREN[spec["kind"]](spec)
    # A plain write (the parent reads the file after the child has exited): the atomic writer would import
    # raybundle into the peers' children and add its import time to their process seconds.
    Path(spec["out"]).write_text(json.dumps(clean_json(result)))
    return 0

