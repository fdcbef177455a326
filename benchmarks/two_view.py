"""Robust two-view geometry and absolute pose, side by side: raybundle vs OpenCV on seeded synthetic scenes.

Run ``python benchmarks/two_view.py`` (``--quick`` for a few scenes while developing, ``--help`` for the rest). It
writes ``two_view.md`` (tables and targets), ``two_view.json`` (configuration, environment, every scene's numbers)
and ``two_view_auc.png`` (essential-matrix AUC@5° vs outlier ratio) into ``--out`` (default benchmarks/results);
``--render-only`` rewrites ``two_view.md`` from the ``two_view.json`` there. The parts live in ``_two_view/``: config
(settings), scenes, methods, cells (runs, summaries, targets) and report.

Scenes are generated once per (task, N, outlier ratio, trial) from fixed seeds, and within a cell every method of a
group (essential matrix, fundamental matrix, PnP) runs on exactly the same scenes; per-group time budgets (see
``--help``) can stop a slow group after fewer scenes than ``--trials``, and the report gives each count:

- **Two-view** (essential and fundamental matrix): PINHOLE camera f = 800, 640×480, principal point at the centre;
  camera 2's centre at distance 1 (the baseline) in a uniformly random direction from camera 1, looking at a random
  point about 5–9 units in front of camera 1 and rolled about its axis by up to ±25° (relative rotations of up to
  about 33°); N points with camera-1 depth 4–10, in front of both cameras and inside both images; Gaussian noise of
  σ = 1 px on every coordinate of both images; a fraction of the correspondences replaced by outliers whose image-2
  point is uniform over image 2.
- **Absolute pose** (PnP): the same camera, N = 1000 points at camera depth 4–10 inside the image, exact 3D points, σ
  = 1 px noise on the 2D points, a uniformly random cam_from_world rotation and a camera centre in [−5, 5]³;
  outliers have a uniform random 2D point.

All methods run in this one process, one scene at a time, each method in turn on the same scene; each call is timed
with ``time.perf_counter`` around the estimator alone (the pose recovery included where it is part of the method,
see the report). Every estimator is called once, untimed, before the timed runs so that numba's kernels are
compiled or loaded from cache. OpenCV runs with ``cv2.setNumThreads(2)``, numba with 2 threads, the BLAS pools with
2 threads.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # _common, _two_view

from _two_view.config import THREAD_ENV, THREADS  # noqa: E402  (standard library only)

for _name, _value in THREAD_ENV.items():  # before numpy / numba / cv2 create their thread pools
    os.environ.setdefault(_name, _value)

import argparse  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

import cv2  # noqa: E402
import numba  # noqa: E402
from _common import _git, _version, base_environment, fmt, render_only, write_report  # noqa: E402
from _two_view.cells import auc_difference, run_cell, targets, time_ratios, warm_up  # noqa: E402
from _two_view.config import (  # noqa: E402
    AUC_THRESHOLDS,
    BASELINE,
    CONFIDENCE,
    DEPTH_RANGE,
    E_BUDGET_S,
    EPIPOLAR_THRESHOLD_PX,
    F_BUDGET_S,
    FOCAL,
    HEIGHT,
    LARGE_RATIOS,
    MAX_ITERATIONS,
    MAX_ROLL_DEG,
    MIN_TRIALS,
    NOISE_PX,
    OUTLIER_RATIOS,
    PNP_BUDGET_S,
    PNP_METHODS,
    PNP_SIZE,
    PNP_SUCCESS_CENTRE,
    PNP_THRESHOLD_PX,
    QUICK_TRIALS,
    SEED,
    SIZES,
    SUCCESS_DEG,
    TRIALS,
    TWO_VIEW_E,
    TWO_VIEW_F,
    WIDTH,
)
from _two_view.methods import Raybundle, methods  # noqa: E402
from _two_view.report import _ms, plot_auc, render_markdown  # noqa: E402


def environment() -> dict:
    env = base_environment(["raybundle", "numpy", "scipy", "numba"],
                           {"opencv": cv2.__version__, "opencv_dist": _version("opencv-python-headless")})
    env.update({
        "git_status_geometry": _git("status", "--porcelain", "--", "src/raybundle/geometry"),
        "threads": {"cv2.getNumThreads()": cv2.getNumThreads(), "numba.get_num_threads()": numba.get_num_threads(),
                    "numba.config.NUMBA_NUM_THREADS": numba.config.NUMBA_NUM_THREADS},
        "thread_env": {k: os.environ.get(k) for k in THREAD_ENV},
    })
    return env


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _floats_or_all(text: str) -> tuple[float, ...] | str:
    return "all" if text.strip() == "all" else _floats(text)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x.strip())


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_TRIALS} scenes per cell, N = {SIZES[0]} only, no time budgets (for development)")
    p.add_argument("--trials", type=int,
                   help=f"scenes per cell at most (default {TRIALS}; {QUICK_TRIALS} with --quick)")
    p.add_argument("--sizes", type=_ints,
                   help=f"two-view N values, comma-separated (default {','.join(map(str, SIZES))})")
    p.add_argument("--ratios", type=_floats,
                   help=f"outlier ratios, comma-separated (default {','.join(map(str, OUTLIER_RATIOS))})")
    p.add_argument("--large-ratios", type=_floats_or_all,
                   help="outlier ratios at which the largest of several N runs (default "
                        f"{','.join(map(str, LARGE_RATIOS))}; 'all' is --ratios)")
    p.add_argument("--e-budget", type=float, default=E_BUDGET_S,
                   help=f"seconds per cell for the essential-matrix methods' calls (default {E_BUDGET_S:g}; 0: none)")
    p.add_argument("--f-budget", type=float, default=F_BUDGET_S,
                   help=f"seconds per cell for the fundamental-matrix methods' calls (default {F_BUDGET_S:g})")
    p.add_argument("--pnp-budget", type=float, default=PNP_BUDGET_S,
                   help=f"seconds per cell for the PnP methods' calls (default {PNP_BUDGET_S:g})")
    p.add_argument("--min-trials", type=int, default=MIN_TRIALS,
                   help=f"scenes per cell and group before a budget can stop it (default {MIN_TRIALS})")
    p.add_argument("--no-budget", action="store_true", help="run every cell to --trials scenes")
    p.add_argument("--no-pnp", action="store_true", help="skip the absolute-pose benchmark")
    p.add_argument("--no-fundamental", action="store_true", help="skip the fundamental-matrix methods")
    p.add_argument("--render-only", action="store_true",
                   help="run nothing: rewrite two_view.md in --out from the two_view.json there")
    args = p.parse_args(argv)
    args.trials = args.trials or (QUICK_TRIALS if args.quick else TRIALS)
    if args.trials < 1 or args.min_trials < 1:
        p.error("--trials and --min-trials must be >= 1")
    args.sizes = args.sizes or ((SIZES[0],) if args.quick else SIZES)
    args.ratios = args.ratios or OUTLIER_RATIOS
    if any(not 0.0 <= r < 1.0 for r in args.ratios):
        p.error("outlier ratios must lie in [0, 1)")
    args.large_ratios = args.ratios if args.large_ratios == "all" else (args.large_ratios or LARGE_RATIOS)
    if args.quick or args.no_budget:
        args.e_budget = args.f_budget = args.pnp_budget = 0.0
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.render_only:
        return render_only(args.out, "two_view", render_markdown)
    cv2.setNumThreads(THREADS)
    numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    env = environment()
    t_start = time.perf_counter()
    print(f"two-view benchmark: N {args.sizes}, outlier ratios {args.ratios}, up to {args.trials} scenes per cell; "
          f"{env['cpu']}, {env['logical_cores']} cores, cv2 threads {cv2.getNumThreads()}, numba threads "
          f"{numba.get_num_threads()}", flush=True)
    rb = Raybundle()
    fns = methods(rb)
    two_view_groups = {"E": (TWO_VIEW_E, args.e_budget, args.min_trials)}
    if not args.no_fundamental:
        two_view_groups["F"] = (TWO_VIEW_F, args.f_budget, args.min_trials)
    pnp_groups = {"PnP": (PNP_METHODS, args.pnp_budget, args.min_trials)}
    active = [m for g in (two_view_groups, {} if args.no_pnp else pnp_groups) for ms, _, _ in g.values() for m in ms]
    warm = warm_up({k: fns[k] for k in active})
    print("[warm-up] " + ", ".join(f"{k} {v['seconds']:.2f} s" + (f" ({v['error']})" if v["error"] else "")
                                   for k, v in warm.items()), flush=True)

    plan = []
    largest = max(args.sizes)
    for n in args.sizes:
        big = n == largest and len(args.sizes) > 1
        for ratio in args.ratios:
            if not big or ratio in args.large_ratios:
                plan.append(("two_view", n, ratio, two_view_groups))
    if not args.no_pnp:
        plan += [("pnp", PNP_SIZE, ratio, pnp_groups) for ratio in args.ratios]

    cells = []
    for i, (task, n, ratio, groups) in enumerate(plan, 1):
        try:
            cell = run_cell(task, n, ratio, args.trials, groups, fns)
        except Exception:
            traceback.print_exc()
            return 1
        if task == "two_view":
            cell["auc_difference_E"] = auc_difference(cell, "raybundle-E", "opencv-E")
        cells.append(cell)
        s = cell["summary"]
        parts = [f"{name} AUC@5 {fmt(s[name]['auc']['5'], '.3f')} med {_ms(s[name]['median_seconds'])} ms"
                 for name in s]
        scenes = ", ".join(f"{g} {k}" for g, k in cell["group_scenes"].items())
        print(f"[{i}/{len(plan)}] {task} N={n} outliers {100 * ratio:.0f}% (scenes: {scenes}; "
              f"{cell['wall_seconds']:.1f} s): " + "; ".join(parts), flush=True)

    rot = [sc["rotation_deg"] for c in cells if c["task"] == "two_view" for sc in c["scenes"]]
    report = {
        "environment": env,
        "config": {"quick": args.quick, "trials": args.trials, "sizes": args.sizes, "ratios": args.ratios,
                   "large_ratios": args.large_ratios, "pnp_size": PNP_SIZE,
                   "budgets_seconds": {"E": args.e_budget, "F": args.f_budget, "PnP": args.pnp_budget},
                   "min_trials": args.min_trials,
                   "seed": SEED, "focal": FOCAL, "image": [WIDTH, HEIGHT], "baseline": BASELINE,
                   "depth_range": DEPTH_RANGE, "max_roll_deg": MAX_ROLL_DEG, "noise_px": NOISE_PX,
                   "epipolar_threshold_px": EPIPOLAR_THRESHOLD_PX, "pnp_threshold_px": PNP_THRESHOLD_PX,
                   "confidence": CONFIDENCE, "max_iterations": MAX_ITERATIONS, "success_deg": SUCCESS_DEG,
                   "pnp_success_centre": PNP_SUCCESS_CENTRE, "auc_thresholds": AUC_THRESHOLDS,
                   "rotation_deg_range": [min(rot), max(rot)] if rot else None},
        "raybundle_options": rb.options_used,
        "raybundle_import_errors": rb.import_errors,
        "warmup": warm,
        "cells": cells,
    }
    report["time_ratios"] = time_ratios(cells)
    report["targets"] = targets(cells)
    notes = []
    if len(args.sizes) > 1 and set(args.large_ratios) != set(args.ratios):
        notes.append(f"N = {largest} ran only at outlier ratio(s) "
                     f"{', '.join(f'{100 * r:.0f}%' for r in args.large_ratios)} (time budget).")
    notes.append("One scene moves an AUC by up to 1/(scenes in the cell); the essential-matrix target row gives a "
                 "95% paired-bootstrap interval for each AUC@5° difference.")
    notes += [f"raybundle.geometry.{k} failed to import: {v}" for k, v in rb.import_errors.items()]
    report["notes"] = notes
    report["config"]["total_seconds"] = time.perf_counter() - t_start

    report, md = write_report(out_dir, "two_view", report, render_markdown)
    written = [out_dir / "two_view.md", out_dir / "two_view.json"]
    if any(c["task"] == "two_view" for c in cells):
        plot_auc(cells, out_dir / "two_view_auc.png")
        written.append(out_dir / "two_view_auc.png")
    print()
    print(md)
    print(f"wrote {', '.join(map(str, written))} in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
