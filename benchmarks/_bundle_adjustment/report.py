"""The bundle-adjustment report: the targets, the markdown tables, the convergence plot and the JSON."""

from __future__ import annotations

from pathlib import Path

from _common import (
    Targets,
    _pct,
    _ratio,
    dump_json,
    fmt,
    machine_line,
    md_cell,
    notes_list,
    ratio_text,
    save_figure,
    targets_table,
)

from .config import (
    BAL_CAMERA_UNKNOWNS,
    CERES_FUNCTION_TOLERANCE,
    DENSE_SCHUR_MAX_UNKNOWNS,
    INITIAL_COST_RTOL,
    MAX_NUM_ITERATIONS,
    PROBLEMS,
    SOLVER_LABELS,
    SOLVERS,
    STARTUP_RUNS,
    STARTUP_TARGET_S,
    THREAD_ENV,
    THREADS,
    TOLERANCES,
    WARMUP_PROBLEM,
)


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



def to_json(report: dict) -> str:
    """The report as indented JSON, histories as columns and lists of numbers on one line."""
    return dump_json(_columnar(report))


def _secs(x) -> str:
    if x is None:
        return "—"
    return f"{x:.3f}" if x < 100 else f"{x:.1f}"


def _rat(x) -> str:
    return ratio_text(x, fine_below=0.1)


def _each_solver(entry: dict, peer: str, key: str) -> str:
    """'; each linear solver: dense_schur 1.2×, ...' for one ratio of the raybundle runs to ``peer``."""
    parts = [f"{s.removeprefix('raybundle-')} {_rat(row.get(peer, {}).get(key))}"
             for s, row in entry["ratios"].items()]
    return f"; each linear solver: {', '.join(parts)}" if parts else ""


def _targets(entries: dict, startup: dict | None = None) -> list[dict]:
    """The performance targets, each with met / not met / not evaluated and its numbers."""
    out = Targets()
    add = out.add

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
                f"{fast}: {fmt(ri, '.4f')} s/it vs pycolmap/Ceres {fmt(pi, '.4f')} s/it = {_rat(_ratio(ri, pi))} "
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
                f"{fast}: {_secs(rt)} s vs SciPy {_secs(st)} s: {fmt(speedup, '.1f')}× faster{bound}"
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
        machine_line(env),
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
        f"{fmt(cfg.get('parent_peak_mib_before_children'), '.0f')} MiB); "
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
            f"{d['reduced_unknowns']:,} unknowns. Best final cost {fmt(e['best_cost'], '.6e')} "
            f"({SOLVER_LABELS.get(e['best_solver'], e['best_solver'])}).",
            "",
            "| solver | initial cost | final cost | RMS px | iters | solve s | s/iter | t→1% | t→0.1% | process s | "
            "peak MiB | base MiB | other load | termination |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for s, r in e["runs"].items():
            label = SOLVER_LABELS.get(s, s)
            if "skipped" in r:
                lines.append(f"| {label} | skipped: {md_cell(r['skipped'], 80)} |" + " |" * 12)
                continue
            if "error" in r:
                lines.append(f"| {label} | **error**: {md_cell(r['error'], 120)} |" + " |" * 12)
                continue
            lines.append(
                f"| {label} | {r['initial_cost']:.6e} | {r['final_cost']:.6e} | {fmt(r['final_rms_px'], '.4f')} | "
                f"{r['iterations']} | {_secs(r['solve_seconds'])} | {fmt(r['seconds_per_iteration'], '.4f')} | "
                f"{_secs(r['time_to']['1%'])} | {_secs(r['time_to']['0.1%'])} | {_secs(r['process_seconds'])} | "
                f"{r['peak_mib']:.0f} | {fmt(r.get('baseline_mib'), '.0f')} | {_pct(r.get('other_cpu_fraction'))} | "
                f"{md_cell(r['termination'], 80)} |"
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

    lines += targets_table(report["targets"], 400)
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
    lines += notes_list(notes, 400)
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

