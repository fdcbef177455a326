"""NeRF on the CPU: held-out PSNR / SSIM of ``raybundle nerf train`` on the lego renders against training time.

Each method runs as a user runs it, ``raybundle nerf train`` in a fresh process with ``--threads 2``, on
``$RAYBUNDLE_DATASETS/nerf_synthetic_lego_train`` (80 views) with every 8th view held out (10 views), at
``--downscale 8`` (100 × 100). The run's own report.json gives the held-out PSNR and SSIM (scikit-image) at the
training-time marks (the clock pauses while the held-out views render), its peak RSS, and the load average at
each mark. Writes benchmarks/results/nerf.md (and nerf.json).

    RAYBUNDLE_DATASETS=... python benchmarks/nerf.py [--methods grid,tiny,nerf] [--minutes 10] [--short-minutes 2]
        [--downscale 8] [--render-only]

``--minutes`` is grid's budget, ``--short-minutes`` tiny's and nerf's (their evaluation is two orders of magnitude
dearer per view, so they are evaluated on ``--short-views`` held-out views).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, datasets_dir, fmt, render_only, thread_env, write_report

NAME = "nerf"
OUT = Path(__file__).resolve().parent / "results"
TARGETS = {5.0: (28.0, 0.93), 10.0: (30.0, None)}


def run_method(method: str, data: Path, minutes: float, downscale: int, eval_views: int | None) -> dict:
    marks = ",".join(str(m) for m in (1, 2, 5, 10, 20) if m <= minutes)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "raybundle.cli",
            "nerf",
            "train",
            str(data),
            "-o",
            tmp,
            "--method",
            method,
            "--downscale",
            str(downscale),
            "--max-minutes",
            str(minutes),
            "--threads",
            "2",
            "--device",
            "cpu",
            "--holdout-every",
            "8",
            "--eval-minutes",
            marks,
            "--quiet",
        ]
        if eval_views:
            cmd += ["--eval-views", str(eval_views)]
        env = {**os.environ, **thread_env(2), "PYTHONPATH": str(REPO / "src")}
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            return {"method": method, "error": proc.stderr[-2000:], "wall_s": wall}
        report = json.loads(Path(tmp, "report.json").read_text())
    return {
        "method": method,
        "minutes": minutes,
        "downscale": downscale,
        "wall_s": wall,
        "load_start": load0,
        "load_end": os.getloadavg()[0],
        "steps": report["steps"],
        "peak_rss_mb": report["peak_rss_mb"],
        "eval_views": eval_views or report["views"]["held_out"],
        "curve": report["curve"],
        "image_size": report["image_size"],
    }


def render(report: dict) -> str:
    lines = [
        "# NeRF on the CPU: lego, held-out PSNR / SSIM against training time",
        "",
        f"Machine: {report['machine']}. Every 8th of the 80 lego views held out (10 views); "
        "`raybundle nerf train --threads 2 --device cpu` in a fresh process per method; the clock counts "
        "training time only (paused while the held-out views render). Load: the 1-minute load average at "
        "each mark (the machine has 2 cores and is shared with other jobs).",
        "",
    ]
    lines += [
        "| method | size | mark (min) | step | held-out PSNR (dB) | SSIM | views | load | peak RSS (MB) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in report["runs"]:
        if "error" in run:
            lines.append(
                f"| {run['method']} | — | failed: {run['error'].splitlines()[-1] if run['error'] else ''} | | | | | | |"
            )
            continue
        size = "x".join(str(v) for v in run["image_size"])
        for c in run["curve"]:
            lines.append(
                f"| {run['method']} | {size} | {fmt(c['minutes'], '.2f')} | {c['step']} | "
                f"{fmt(c['psnr'], '.2f')} | {fmt(c['ssim'], '.4f')} | {run['eval_views']} | "
                f"{fmt(c.get('load'), '.1f')} | {fmt(run['peak_rss_mb'], '.0f')} |"
            )
    lines += ["", "## Targets (grid, 100 x 100, 2 CPU threads)", ""]
    grid = next((r for r in report["runs"] if r["method"] == "grid" and "error" not in r), None)
    for mark, (psnr_t, ssim_t) in TARGETS.items():
        hit = None if grid is None else next((c for c in grid["curve"] if c.get("mark") == mark), None)
        if hit is None:
            lines.append(f"- {mark:g} min: not measured")
            continue
        ok = hit["psnr"] >= psnr_t and (ssim_t is None or hit["ssim"] >= ssim_t)
        want = f">= {psnr_t} dB" + (f", SSIM >= {ssim_t}" if ssim_t else "")
        lines.append(
            f"- {mark:g} min ({want}): {hit['psnr']:.2f} dB, SSIM {hit['ssim']:.4f} at load "
            f"{hit.get('load', 0):.1f} — {'met' if ok else 'NOT met'}"
        )
    lines += ["", "## Not run", ""] + [f"- {x}" for x in report.get("not_run", [])]
    if report.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {x}" for x in report["notes"]]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="grid,tiny,nerf")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--short-minutes", type=float, default=2.0)
    ap.add_argument("--short-views", type=int, default=2)
    ap.add_argument("--downscale", type=int, default=8)
    ap.add_argument("--render-only", action="store_true")
    args = ap.parse_args()
    if args.render_only:
        return render_only(OUT, NAME, render)
    data = datasets_dir("nerf_synthetic_lego_train")
    runs = []
    for method in args.methods.split(","):
        minutes = args.minutes if method == "grid" else args.short_minutes
        views = None if method == "grid" else args.short_views
        print(f"{method}: {minutes} min ...", flush=True)
        runs.append(run_method(method, data, minutes, args.downscale, views))
        print(json.dumps({k: v for k, v in runs[-1].items() if k != "curve"}), flush=True)
    report = {
        "machine": f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f} at the end",
        "runs": runs,
        "not_run": [
            "grid at 200 x 200 and 400 x 400 (10 and 20 minutes): no time left on the shared machine",
            "tiny and nerf at 5 and 10 minutes (only the short budget above)",
            "grid on CUDA at 800 x 800: the GPU machine was not lent to this session",
            "NeRF from raybundle sfm's own cameras on the 80 views",
        ],
    }
    _, md = write_report(OUT, NAME, report, render)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
