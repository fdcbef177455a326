"""The two-view report: markdown tables and the AUC plot, rendered from the report dict (or its JSON)."""

from __future__ import annotations

import json
from pathlib import Path

from _common import (
    _pct,
    clean_json,
    fmt,
    machine_line,
    md_cell,
    notes_list,
    ratio_text,
    save_figure,
    targets_table,
)

from .config import (
    BASELINE,
    CONFIDENCE,
    DEPTH_RANGE,
    EPIPOLAR_THRESHOLD_PX,
    FOCAL,
    HEIGHT,
    LABELS,
    MAX_ITERATIONS,
    MAX_ROLL_DEG,
    NOISE_PX,
    OTHER_LOAD_WARN,
    PNP_CENTRE_BOX,
    PNP_METHODS,
    PNP_SIZE,
    PNP_SUCCESS_CENTRE,
    PNP_THRESHOLD_PX,
    SUCCESS_DEG,
    THREAD_ENV,
    THREADS,
    TWO_VIEW_E,
    TWO_VIEW_F,
    WIDTH,
)


def _ms(x) -> str:
    return "—" if x is None else (f"{1e3 * x:.2f}" if x < 0.1 else f"{1e3 * x:.1f}")


def _table(cells: list[dict], names: tuple, task: str) -> list[str]:
    if task == "two_view":
        head = ("| N | outliers | method | scenes | success | AUC@5° | AUC@10° | med. rot. err ° | med. t-dir err ° | "
                "median ms | mean ms | inlier precision | inlier recall | failures |")
    else:
        head = ("| N | outliers | method | scenes | success | AUC@5° (rot.) | AUC@10° (rot.) | med. rot. err ° | "
                "med. centre err | median ms | mean ms | inlier precision | inlier recall | failures |")
    lines = [head, "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for c in cells:
        for name in names:
            s = c["summary"].get(name)
            if s is None:
                continue
            second = s.get("median_translation_deg") if task == "two_view" else s.get("median_centre_error")
            fails = "; ".join(s["errors"])
            lines.append(
                f"| {c['n']} | {100 * c['outlier_ratio']:.0f}% | {LABELS[name]} | {s['scenes']} | "
                f"{_pct(s['success'])} | "
                f"{fmt(s['auc']['5'])} | {fmt(s['auc']['10'])} | {fmt(s['median_rotation_deg'])} | "
                f"{fmt(second, '.3f' if task == 'two_view' else '.4f')} | {_ms(s['median_seconds'])} | "
                f"{_ms(s['mean_seconds'])} | {fmt(s['mean_precision'])} | {fmt(s['mean_recall'])} | "
                f"{md_cell(fails, 120) if fails else ''} |")
    return lines


def render_markdown(report: dict) -> str:
    env, cfg = report["environment"], report["config"]
    v = env["versions"]
    cells = report["cells"]
    pending = env.get("git_status_geometry")
    geometry_status = f"; uncommitted in src/raybundle/geometry: `{md_cell(pending, 300)}`" if pending else ""
    b = cfg["budgets_seconds"]
    if any(b.values()):
        budget_text = (
            "within a cell, scene k is generated once and run through every method of each group (essential matrix: "
            "raybundle, OpenCV RANSAC, OpenCV USAC_MAGSAC; fundamental matrix: its three; PnP: its three). To keep "
            "the run short a group stops drawing scenes once its own calls in the cell have taken "
            f"E {b['E']:g} s, F {b['F']:g} s, PnP {b['PnP']:g} s (after at least {cfg['min_trials']} scenes), so the "
            "slow high-outlier cells have fewer scenes — the *scenes* column gives the count, and all methods of a "
            "group share exactly those scenes (the first k of the cell).")
    else:
        budget_text = (f"every cell ran {cfg['trials']} scenes through every method (no time budget); every method "
                       "of a cell saw the same scenes.")
    options = md_cell(json.dumps(clean_json(report.get("raybundle_options", {}))), 600)
    warm_text = ", ".join(f"{k} {x['seconds']:.2f} s" for k, x in report["warmup"].items())
    lines = [
        "# Robust two-view geometry and absolute pose: raybundle vs OpenCV",
        "",
        f"- **Date**: {env['date']}",
        machine_line(env),
        f"- **Versions**: raybundle {v['raybundle']} (git {env['git_commit']}"
        f"{', with uncommitted changes' if env['git_dirty'] else ''}"
        f"{geometry_status}"
        f"), Python {env['python']}, numpy {v['numpy']}, scipy {v['scipy']}, numba {v['numba']}, "
        f"OpenCV {v['opencv']} (opencv-python-headless {v['opencv_dist']})",
        f"- **Threads**: `cv2.setNumThreads({THREADS})` → cv2.getNumThreads() = "
        f"{env['threads']['cv2.getNumThreads()']}; numba.get_num_threads() = "
        f"{env['threads']['numba.get_num_threads()']} "
        f"(NUMBA_NUM_THREADS {env['threads']['numba.config.NUMBA_NUM_THREADS']});"
        f" {', '.join(sorted(THREAD_ENV))} = {THREADS}. Everything runs in one process, one call at a time.",
        f"- **Scenes** (seeded; up to {cfg['trials']} per cell, the same scenes for every method of a group): "
        f"PINHOLE f = {FOCAL:g}, "
        f"{WIDTH}×{HEIGHT}, principal point at the centre. Two-view: camera 2 at baseline {BASELINE:g} in a uniformly "
        f"random direction, looking at a random point 5–9 units ahead of camera 1 and rolled by up to "
        f"±{MAX_ROLL_DEG:g}° (relative rotation {fmt(cfg.get('rotation_deg_range', [None])[0], '.1f')}–"
        f"{fmt(cfg.get('rotation_deg_range', [None, None])[1], '.1f')}° over the scenes); points at camera-1 depth "
        f"{DEPTH_RANGE[0]:g}–{DEPTH_RANGE[1]:g}, in front of both cameras and inside both images; Gaussian noise "
        f"σ = {NOISE_PX:g} px on both images; outliers = correspondences whose image-2 point is replaced by a uniform "
        f"random pixel. PnP: {PNP_SIZE} points at camera depth {DEPTH_RANGE[0]:g}–{DEPTH_RANGE[1]:g} inside the image, "
        f"exact 3D, σ = {NOISE_PX:g} px on the 2D points, random rotation, camera centre in "
        f"[−{PNP_CENTRE_BOX:g}, {PNP_CENTRE_BOX:g}]³; outliers = uniform random 2D points.",
        f"- **Settings (both sides)**: epipolar threshold {EPIPOLAR_THRESHOLD_PX:g} px, PnP reprojection threshold "
        f"{PNP_THRESHOLD_PX:g} px, confidence {CONFIDENCE}, at most {MAX_ITERATIONS} RANSAC iterations (OpenCV "
        "`maxIters` / `iterationsCount`; OpenCV's own default for findEssentialMat/findFundamentalMat is 1000). "
        f"raybundle options set: {options}; every other "
        "raybundle option at its default. OpenCV RNG seeded per call with `cv2.setRNGSeed`; raybundle seeded per call.",
        f"- **Scene counts**: {budget_text}",
        "- **What is timed**: raybundle `estimate_essential` (RANSAC + its own pose/cheirality) vs "
        "`cv2.findEssentialMat` + `cv2.recoverPose` (with findEssentialMat's mask); raybundle `estimate_fundamental` "
        "vs `cv2.findFundamentalMat` alone — the pose of every F is then recovered *untimed and the same way*: E = "
        "Kᵀ·F·K, `cv2.recoverPose` with that method's inlier mask; raybundle `estimate_absolute_pose` vs "
        "`cv2.solvePnPRansac` (distortion None). Wall time with `time.perf_counter`, after one untimed warm-up call "
        f"of every method ({md_cell(warm_text, 600)}).",
        f"- **Metrics**: rotation error = angle of R_estᵀ·R_gt; translation-direction error = angle between t_est and "
        "t_gt (cam2_from_cam1, *signed*: a reversed t counts 180°, stricter than SuperGlue's min(e, 180° − e)); pose "
        "error = max of the two (PnP: the rotation error); *AUC@k°* = area under the recall-vs-pose-error curve from "
        "0 to k°, divided by k (SuperGlue/LoFTR `pose_auc`), failures counting as ∞; *success* = a pose returned "
        f"and pose error < {SUCCESS_DEG:g}° (PnP: rotation error < {SUCCESS_DEG:g}° and camera-centre error < "
        f"{PNP_SUCCESS_CENTRE:g} units); medians are over all scenes (a failure counts as ∞); camera-centre error = "
        "‖C_est − C_gt‖ (scene units, depths 4–10); inlier precision / recall = the method's returned inlier mask "
        "(OpenCV: findEssentialMat/findFundamentalMat/solvePnPRansac mask; raybundle: `inlier_mask`) against the "
        "generated inliers, averaged over scenes (an outlier that happens to fall near its epipolar line counts as a "
        "false positive).",
        "",
        "## Essential matrix (calibrated relative pose)",
        "",
        "The target compares raybundle with `cv2.findEssentialMat(method=cv2.RANSAC)`; the USAC_MAGSAC row (same "
        "threshold, confidence and iteration cap) is a reference for OpenCV's stronger estimator.",
        "",
        *_table([c for c in cells if c["task"] == "two_view"], TWO_VIEW_E, "two_view"),
        "",
        "## Fundamental matrix (pose via E = Kᵀ·F·K, recovered the same way for every method)",
        "",
        *_table([c for c in cells if c["task"] == "two_view"], TWO_VIEW_F, "two_view"),
        "",
        f"## Absolute pose (PnP, N = {PNP_SIZE})",
        "",
        "AUC here is over the rotation error.",
        "",
        *_table([c for c in cells if c["task"] == "pnp"], PNP_METHODS, "pnp"),
        "",
        "## raybundle / OpenCV time ratios",
        "",
        "raybundle's median (mean) time per call over the OpenCV method's, on the same scenes; below 1× raybundle is "
        "faster.",
        "",
        "| task | N | outliers | raybundle | vs | ratio (median) | ratio (mean) |",
        "|---|---:|---:|---|---|---:|---:|",
    ]
    for row in report["time_ratios"]:
        for peer, r in row["median"].items():
            lines.append(f"| {row['task']} | {row['n']} | {100 * row['outlier_ratio']:.0f}% | {LABELS[row['method']]} "
                         f"| {LABELS[peer]} | {ratio_text(r)} | {ratio_text(row['mean'][peer])} |")
    lines += ["", *targets_table(report["targets"], 2000), ""]
    notes = list(report.get("notes", []))
    ref = [c for c in cells if {"raybundle-E", "opencv-E-MAGSAC"} <= c["summary"].keys()]
    if ref:
        notes.append("Reference, not a target: OpenCV's USAC_MAGSAC essential matrix vs raybundle, AUC@5° "
                     + "; ".join(f"N={c['n']} {100 * c['outlier_ratio']:.0f}%: "
                                 f"{fmt(c['summary']['opencv-E-MAGSAC']['auc']['5'])} vs "
                                 f"{fmt(c['summary']['raybundle-E']['auc']['5'])}" for c in ref) + ".")
    for c in cells:
        if c["other_cpu_fraction"] is not None and c["other_cpu_fraction"] > OTHER_LOAD_WARN:
            notes.append(f"{c['task']} N={c['n']} {100 * c['outlier_ratio']:.0f}%: other processes used "
                         f"{100 * c['other_cpu_fraction']:.0f}% of the CPUs while this cell ran; its timings are "
                         "disturbed.")
    lines += notes_list(notes, 600)
    lines.append("")
    return "\n".join(lines)


def plot_auc(cells: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), dpi=120)
    sizes = sorted({c["n"] for c in cells if c["task"] == "two_view"})
    styles = {"raybundle-E": ("raybundle", "tab:blue", "o", 2.0),
              "opencv-E": ("OpenCV RANSAC", "tab:orange", "s", 2.0),
              "opencv-E-MAGSAC": ("OpenCV USAC_MAGSAC (reference)", "tab:gray", "^", 1.0)}
    for k, n in enumerate(sizes):
        sel = sorted((c for c in cells if c["task"] == "two_view" and c["n"] == n), key=lambda c: c["outlier_ratio"])
        x = [100 * c["outlier_ratio"] for c in sel]
        for name, (who, color, marker, width) in styles.items():
            if any(name not in c["summary"] for c in sel):
                continue
            style = {"color": color, "marker": marker, "linewidth": width, "linestyle": ("-", "--", ":")[k % 3],
                     "markerfacecolor": color if k == 0 else "none", "markersize": 7 if k == 0 else 10,
                     "label": f"{who}, N={n}"}
            axes[0].plot(x, [c["summary"][name]["auc"]["5"] for c in sel], **style)
            axes[1].plot(x, [1e3 * c["summary"][name]["median_seconds"] for c in sel], **style)
    axes[0].set_ylabel("AUC@5° of the pose error")
    axes[0].set_ylim(0.0, 1.0)
    axes[1].set_ylabel("median ms per call")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("outlier ratio (%)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Essential matrix: raybundle estimate_essential vs cv2.findEssentialMat + recoverPose "
                 f"({THREADS} threads)", fontsize=10)
    fig.tight_layout()
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)

