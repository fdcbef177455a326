"""NeRF on the CPU: held-out PSNR / SSIM of ``raybundle nerf train`` on the lego renders against training time.

Every run is ``raybundle nerf train`` as a user runs it, in a fresh process with ``--threads 2`` (unless a row says
otherwise), on ``$RAYBUNDLE_DATASETS/nerf_synthetic_lego_train`` (80 views) with every 8th view held out (10
views). The run's own report.json gives the held-out PSNR and SSIM (scikit-image) at the training-time marks (the
clock pauses while the held-out views render), its peak RSS and the load average at each mark. Three sections,
each of which can run alone (``--only``) and is merged into the report already there:

- ``curves``: grid, tiny and nerf at 100 × 100 (downscale 8) after 1, 2, 5 and 10 minutes; grid at 200 × 200 and
  400 × 400 after 5, 10 and 20 minutes. tiny and nerf are evaluated on 2 held-out views (their rendering costs two
  orders of magnitude more per view than the grid's).
- ``sfm``: ``raybundle sfm`` on the 80 views (composited on white, as RGB), then grid on its cameras, beside grid on
  the ground-truth cameras at the same budget (5 minutes); the same 10 views held out in both.
- ``choices``: one-minute grid runs at 100 × 100 that change one thing each (batch size, samples per ray, hash
  table size, occupancy grid, threads, bfloat16, torch.compile), against the defaults.

    RAYBUNDLE_DATASETS=... python benchmarks/nerf.py [--only curves,sfm,choices] [--results DIR] [--render-only]

Writes benchmarks/results/nerf.md (and nerf.json).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, base_environment, datasets_dir, fmt, render_only, thread_env, write_report

NAME = "nerf"
OUT = Path(__file__).resolve().parent / "results"
SECTIONS = ("curves", "sfm", "choices")
TARGETS = {5.0: (28.0, 0.93), 10.0: (30.0, None)}
# (method, downscale, minutes, marks, held-out views evaluated (None: all 10))
CURVES = [
    ("grid", 8, 10.0, (1, 2, 5, 10), None),
    ("tiny", 8, 10.0, (1, 2, 5, 10), 2),
    ("nerf", 8, 10.0, (1, 2, 5, 10), 2),
    ("grid", 4, 20.0, (5, 10, 20), None),
    ("grid", 2, 20.0, (5, 10, 20), None),
]
SFM_MINUTES = 5.0
CHOICE_MINUTES = 1.0
# (label, extra arguments of nerf train): one change each against the defaults (the first row).
CHOICES = [
    ("defaults (2^15 samples a step, 250 steps a diagonal, 2^17 table, 64^3 occupancy, float32)", []),
    ("batch 2^14 samples", ["--set", "batch_samples=16384"]),
    ("batch 2^16 samples", ["--set", "batch_samples=65536"]),
    ("125 steps a diagonal (half the samples per ray)", ["--set", "steps_per_diagonal=125"]),
    ("hash table 2^19", ["--set", "log2_table_size=19"]),
    ("1 thread", ["--threads", "1"]),
    ("bfloat16 MLPs (autocast)", ["--precision", "bfloat16"]),
    ("torch.compile of the MLPs", ["--compile"]),
]


def train_run(data: Path, out: Path, args: list[str], threads: int = 2) -> dict:
    """``raybundle nerf train DATA -o OUT ARGS`` in a fresh process: its report.json plus wall time and load."""
    cmd = [sys.executable, "-m", "raybundle.cli", "nerf", "train", str(data), "-o", str(out), "--device", "cpu",
           "--holdout-every", "8", "--quiet", *args]
    if "--threads" not in args:
        cmd += ["--threads", str(threads)]
    # torch.compile's caches start empty, as on a user's first --compile run (its compilation is in the wall time).
    env = {**os.environ, **thread_env(threads), "PYTHONPATH": str(REPO / "src"),
           "TORCHINDUCTOR_CACHE_DIR": str(out.parent / "inductor-cache")}
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"args": args, "error": proc.stderr[-2000:], "wall_s": wall}
    report = json.loads((out / "report.json").read_text())
    return {
        "args": args,
        "wall_s": wall,
        "load_start": load0,
        "load_end": os.getloadavg()[0],
        "steps": report["steps"],
        "minutes": report["minutes"],
        "peak_rss_mb": report["peak_rss_mb"],
        "eval_views": report["views"]["held_out"],
        "curve": report["curve"],
        "image_size": report["image_size"],
        "held_out_names": report.get("held_out_names"),
    }


def run_curves(data: Path, only: set[str] | None = None, earlier: list[dict] | None = None) -> list[dict]:
    """The CURVES runs (``only``: of these methods, each "method" or "method@downscale"; the other runs are kept
    from ``earlier``, in CURVES order)."""
    env = base_environment(["torch"])
    kept = {(r["method"], r["downscale"]): r for r in earlier or []}
    runs = []
    for method, downscale, minutes, marks, views in CURVES:
        if only and method not in only and f"{method}@{downscale}" not in only:
            if (method, downscale) in kept:
                runs.append(kept[(method, downscale)])
            continue
        print(f"curves: {method} at downscale {downscale}, {minutes:g} min ...", flush=True)
        args = ["--method", method, "--downscale", str(downscale), "--max-minutes", str(minutes),
                "--eval-minutes", ",".join(str(m) for m in marks)]
        if views:
            args += ["--eval-views", str(views)]
        with tempfile.TemporaryDirectory() as tmp:
            run = train_run(data, Path(tmp) / "run", args)
        run.update(method=method, downscale=downscale, budget_minutes=minutes, date=env["date"],
                   commit=env["git_commit"])
        if views:
            run["eval_views"] = views
        runs.append(run)
        print(json.dumps({k: v for k, v in run.items() if k != "curve"}), flush=True)
    return runs


def _composited_copies(data: Path, dst: Path) -> list[str]:
    """The lego frames composited on white as RGB PNGs named r_000.png ... (so that name order is frame order and
    the sparse model's every 8th image is the transforms file's every 8th frame); returns the frame names."""
    import numpy as np
    from PIL import Image

    frames = json.loads((data / "transforms_train.json").read_text())["frames"]
    dst.mkdir(parents=True)
    names = []
    for k, fr in enumerate(frames):
        src = data / (fr["file_path"] if fr["file_path"].endswith(".png") else fr["file_path"] + ".png")
        rgba = np.asarray(Image.open(src).convert("RGBA"), dtype=np.float32) / 255.0
        rgb = rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])
        Image.fromarray(np.round(rgb * 255).astype(np.uint8)).save(dst / f"r_{k:03d}.png")
        names.append(Path(src).name)
    return names


def run_sfm(data: Path, work: Path | None = None, reuse: dict | None = None) -> dict:
    """grid on the ground-truth cameras and on ``raybundle sfm``'s. ``work``: a folder that keeps the copies and
    the sfm output (a second run reuses them, with the sfm time recorded there); ``reuse``: an earlier section
    whose ground-truth run is kept (the transforms loader it measured is not what a rerun changes)."""
    marks = "1,2,5"
    args = ["--downscale", "8", "--max-minutes", str(SFM_MINUTES), "--eval-minutes", marks]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(work) if work else Path(tmp)
        if reuse and "error" not in reuse.get("gt", {"error": 1}):
            gt = reuse["gt"]
        else:
            print("sfm: grid on the ground-truth cameras ...", flush=True)
            gt = train_run(data, Path(tmp) / "gt", args)
        timing = root / "sfm_seconds.json"
        if (root / "sfm" / "report.json").is_file() and timing.is_file():
            stored = json.loads(timing.read_text())
            frames, sfm_s, sfm_load = stored["frames"], stored["seconds"], stored.get("load_end")
        else:
            shutil.rmtree(root / "images", ignore_errors=True)
            shutil.rmtree(root / "sfm", ignore_errors=True)
            frames = _composited_copies(data, root / "images")
            print("sfm: raybundle sfm on the 80 views ...", flush=True)
            env = {**os.environ, **thread_env(2), "PYTHONPATH": str(REPO / "src")}
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "raybundle.cli", "sfm", str(root / "images"), "-o",
                                   str(root / "sfm"), "--quiet"], env=env, capture_output=True, text=True)
            sfm_s = time.perf_counter() - t0
            if proc.returncode != 0:
                return {"gt": gt, "sfm_error": proc.stderr[-2000:], "sfm_s": sfm_s}
            timing.write_text(json.dumps({"frames": len(frames), "seconds": sfm_s, "load_end": os.getloadavg()[0]}))
            frames, sfm_load = len(frames), os.getloadavg()[0]
        print("sfm: grid on raybundle's cameras ...", flush=True)
        ours = train_run(root / "sfm", Path(tmp) / "ours", args)
        rot = _rotation_errors(data, root / "sfm")
    return {"gt": gt, "sfm": ours, "sfm_s": sfm_s, "registered": rot["registered"], "frames": frames,
            "rotation_error_deg": rot["median_deg"], "wrong_cameras": rot["wrong"],
            "gt_reused": bool(reuse and gt is reuse.get("gt")),
            "sfm_load_end": sfm_load}


def _rotation_errors(data: Path, sfm_dir: Path) -> dict:
    """Registered count, the median rotation error (degrees) of the sparse model against the frames' ground truth
    after a robust Sim(3) alignment of the centres (``align_and_compare_poses``, as benchmarks/sfm.py measures), and
    the images whose error exceeds 5 degrees: a camera turned the wrong way shows there, not in the median."""
    from raybundle.io.colmap import read_model
    from raybundle.io.nerf import read_transforms_json
    from raybundle.registration.evaluate import align_and_compare_poses

    models = sorted(p for p in (sfm_dir / "sparse").iterdir() if p.name.isdigit())
    rec = read_model(str(models[0]))
    gt = read_transforms_json(data / "transforms_train.json", image_size=(800, 800))
    reference = {f"r_{k:03d}.png": frame.cam_from_world for k, frame in enumerate(gt.values())}
    poses = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
    cmp = align_and_compare_poses(poses, reference)
    errors = dict(zip(cmp.names, cmp.rotation_errors_deg.tolist(), strict=True))
    wrong = {n: round(e, 1) for n, e in errors.items() if n in poses and e > 5.0}
    return {"registered": len(poses), "median_deg": cmp.median_rotation_error_deg, "wrong": wrong}


def run_choices(data: Path) -> list[dict]:
    rows = []
    for label, extra in CHOICES:
        print(f"choices: {label} ...", flush=True)
        args = ["--downscale", "8", "--max-minutes", str(CHOICE_MINUTES), "--eval-minutes", str(CHOICE_MINUTES),
                *extra]
        with tempfile.TemporaryDirectory() as tmp:
            run = train_run(data, Path(tmp) / "run", args)
        run["label"] = label
        rows.append(run)
        print(json.dumps({k: v for k, v in run.items() if k != "curve"}), flush=True)
    return rows


# ---------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------


def _mark(run: dict, mark: float) -> dict | None:
    return next((c for c in run.get("curve", []) if c.get("mark") == mark), None)


def _last(run: dict) -> dict | None:
    return run["curve"][-1] if run.get("curve") else None


def _error_line(run: dict) -> str:
    err = (run.get("error") or "").strip().splitlines()
    return err[-1] if err else "failed"


def _render_curves(runs: list[dict]) -> list[str]:
    lines = [
        "## Held-out PSNR and SSIM against training time",
        "",
        "| method | size | mark (min) | step | held-out PSNR (dB) | SSIM | views | load | peak RSS (MB) | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        if "error" in run:
            lines.append(f"| {run['method']} | — | failed: {_error_line(run)} | | | | | | | |")
            continue
        size = "×".join(str(v) for v in run["image_size"])
        for c in run["curve"]:
            lines.append(
                f"| {run['method']} | {size} | {fmt(c['minutes'], '.2f')} | {c['step']} | {fmt(c['psnr'], '.2f')} | "
                f"{fmt(c['ssim'], '.4f')} | {run['eval_views']} | {fmt(c.get('load'), '.1f')} | "
                f"{fmt(run['peak_rss_mb'], '.0f')} | {fmt(run['wall_s'], '.0f')} |"
            )
    dated = sorted({(r.get("date", "")[:16], r.get("commit", "")) for r in runs if r.get("date")})
    if len(dated) > 1:
        parts = []
        for when, commit in dated:
            which = [f"{r['method']} {'×'.join(map(str, r.get('image_size', [])))}" for r in runs
                     if (r.get("date", "")[:16], r.get("commit", "")) == (when, commit)]
            parts.append(f"{', '.join(which)} on {when} (git {commit})")
        lines += ["", "Rows measured at: " + "; ".join(parts) + "."]
    lines += ["", "## Targets (grid, 100 × 100, 2 CPU threads)", "", "| target | figure | status |", "|---|---|---|"]
    grid = next((r for r in runs if r["method"] == "grid" and r["downscale"] == 8 and "error" not in r), None)
    for mark, (psnr_t, ssim_t) in TARGETS.items():
        want = f"≥ {psnr_t:g} dB" + (f" and SSIM ≥ {ssim_t}" if ssim_t else "") + f" after {mark:g} min"
        hit = None if grid is None else _mark(grid, mark)
        if hit is None:
            lines.append(f"| {want} | not measured | — |")
            continue
        ok = hit["psnr"] >= psnr_t and (ssim_t is None or hit["ssim"] >= ssim_t)
        lines.append(
            f"| {want} | {hit['psnr']:.2f} dB, SSIM {hit['ssim']:.4f} (step {hit['step']}, load "
            f"{hit.get('load', 0):.1f}) | {'met' if ok else '**not met**'} |"
        )
    return lines


def _render_sfm(sfm: dict) -> list[str]:
    lines = ["## From raybundle's own cameras", ""]
    if "sfm_error" in sfm:
        return [*lines, f"`raybundle sfm` failed after {sfm['sfm_s']:.0f} s: {sfm['sfm_error'].splitlines()[-1]}"]
    lines += [
        f"`raybundle sfm` on the {sfm['frames']} views (RGB, composited on white) registered {sfm['registered']} "
        f"of them in {sfm['sfm_s']:.0f} s (load {fmt(sfm.get('sfm_load_end'), '.1f')} at its end), with a median "
        f"rotation error of {fmt(sfm['rotation_error_deg'], '.3f')}° against the ground truth (after a robust "
        "Sim(3) alignment). grid then trained on its sparse model "
        f"(undistorted to pinhole, downscale 8, every 8th image held out, {SFM_MINUTES:g} minutes), beside grid on "
        "the ground-truth cameras with the same budget. The held-out views are the same images in both; their "
        "cameras are raybundle's own in its rows (as in every NeRF evaluation on COLMAP poses).",
        "",
        "| cameras | mark (min) | step | held-out PSNR (dB) | SSIM | load |",
        "|---|---|---|---|---|---|",
    ]
    for label, key in (("ground truth", "gt"), ("raybundle sfm", "sfm")):
        run = sfm.get(key, {})
        if "error" in run:
            lines.append(f"| {label} | failed: {_error_line(run)} | | | | |")
            continue
        for c in run.get("curve", []):
            lines.append(f"| {label} | {fmt(c['minutes'], '.2f')} | {c['step']} | {fmt(c['psnr'], '.2f')} | "
                         f"{fmt(c['ssim'], '.4f')} | {fmt(c.get('load'), '.1f')} |")
    wrong = sfm.get("wrong_cameras")
    if wrong:
        lines += ["", f"{len(wrong)} of the registered cameras are turned the wrong way (their rotation error, "
                      "degrees): " + ", ".join(f"{n} {e}°" for n, e in wrong.items())
                  + ". The median does not show them."]
    if sfm.get("gt_reused"):
        lines += ["", "The ground-truth rows are kept from the section's earlier run (`--reuse-gt`): the transforms "
                      "loader they measure did not change."]
    gt_names, our_names = sfm.get("gt", {}).get("held_out_names"), sfm.get("sfm", {}).get("held_out_names")
    if gt_names and our_names:
        same = [Path(n).stem for n in gt_names] == [f"r_{int(Path(n).stem[2:])}" for n in our_names]
        lines += ["", f"Held out in both: {', '.join(Path(n).stem for n in our_names)} "
                      f"({'the same frames' if same else 'NOT the same frames'})."]
    return lines


def _render_choices(rows: list[dict]) -> list[str]:
    lines = [
        f"## What makes the CPU fast: one change at a time ({CHOICE_MINUTES:g}-minute grid runs, 100 × 100)",
        "",
        "Each row changes one thing against the first; steps a second and the held-out PSNR / SSIM are at the "
        f"{CHOICE_MINUTES:g}-minute training mark; wall is the whole process (start-up, compilation, evaluation).",
        "",
        "| change | steps | steps / s | held-out PSNR (dB) | SSIM | peak RSS (MB) | wall (s) | load |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        if "error" in row:
            lines.append(f"| {row['label']} | failed: {_error_line(row)} | | | | | | |")
            continue
        c = _mark(row, CHOICE_MINUTES) or _last(row)
        rate = c["step"] / (60.0 * c["minutes"]) if c and c["minutes"] else None
        lines.append(
            f"| {row['label']} | {c['step']} | {fmt(rate, '.1f')} | {fmt(c['psnr'], '.2f')} | "
            f"{fmt(c['ssim'], '.4f')} | {fmt(row['peak_rss_mb'], '.0f')} | {fmt(row['wall_s'], '.0f')} | "
            f"{fmt(c.get('load'), '.1f')} |"
        )
    lines += ["", "`channels_last` is a memory layout for 4-D (image) tensors; the fields here have only 2-D "
              "activations (samples × features), so it does not apply and is not measured."]
    return lines


def render(report: dict) -> str:
    env = report.get("environment", {})
    lines = [
        "# NeRF on the CPU: lego, held-out PSNR / SSIM against training time",
        "",
        f"Machine: {env.get('cpu', '?')}, {env.get('logical_cores', '?')} logical cores; torch "
        f"{env.get('versions', {}).get('torch', '?')}. Every 8th of the 80 lego views is held out (10 views); each "
        "row is `raybundle nerf train --device cpu --threads 2` in a fresh process; the clock counts training time "
        "only (paused while the held-out views render); wall is the whole process. Load: the 1-minute load "
        "average at each mark (2 cores: a load near 2 is this run alone).",
        "",
    ]
    for key, fn in (("curves", _render_curves), ("sfm", _render_sfm), ("choices", _render_choices)):
        if key in report:
            lines += fn(report[key])
            lines.append("")
            when = report.get("section_dates", {}).get(key)
            if when:
                lines += [f"_{key}: measured {when} at git {report.get('section_commits', {}).get(key, '?')}._", ""]
    lines += ["## Not run", ""]
    lines += [f"- {x}" for x in report.get("not_run", [])] or ["- Nothing."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(SECTIONS), help="sections to run, of " + ", ".join(SECTIONS))
    ap.add_argument("--results", type=Path, default=OUT, help="folder of nerf.json / nerf.md")
    ap.add_argument("--work", type=Path, default=None, help="sfm section: keep (and reuse) its images and sfm output")
    ap.add_argument("--reuse-gt", action="store_true", help="sfm section: keep the ground-truth run already reported")
    ap.add_argument("--curves", default=None, help="curves section: rerun these only (e.g. tiny,nerf or grid@8)")
    ap.add_argument("--render-only", action="store_true")
    args = ap.parse_args()
    if args.render_only:
        return render_only(args.results, NAME, render)
    sections = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise SystemExit(f"--only: unknown section(s) {', '.join(sorted(unknown))}; choose of {', '.join(SECTIONS)}")
    data = datasets_dir("nerf_synthetic_lego_train")
    path = args.results / f"{NAME}.json"
    report = json.loads(path.read_text()) if path.is_file() else {}
    report.setdefault("section_dates", {})
    report.setdefault("section_commits", {})
    for section in sections:
        env = base_environment(["torch", "numpy", "numba", "scikit-image"])
        if section == "sfm":
            result = run_sfm(data, args.work, report.get("sfm") if args.reuse_gt else None)
        elif section == "curves":
            only = {m.strip() for m in args.curves.split(",") if m.strip()} if args.curves else None
            earlier = report.get("curves") or []
            for r in earlier:  # runs from before runs carried their own date take the section's
                r.setdefault("date", report["section_dates"].get("curves", ""))
                r.setdefault("commit", report["section_commits"].get("curves", ""))
            result = run_curves(data, only, earlier)
        else:
            result = run_choices(data)
        report = json.loads(path.read_text()) if path.is_file() else report  # another section may have landed
        report.setdefault("section_dates", {})[section] = env["date"]
        report.setdefault("section_commits", {})[section] = env["git_commit"]
        report["environment"] = env
        report[section] = result
        report["not_run"] = ["grid on CUDA at 800 × 800: the GPU machine was not lent to this session"]
        write_report(args.results, NAME, report, render)
    print((args.results / f"{NAME}.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
