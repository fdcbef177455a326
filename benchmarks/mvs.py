"""Dense multi-view stereo on the Middlebury temple (templeSparseRing, 16 images at 640x480): raybundle's
PatchMatch and fusion, timed per stage in fresh processes, scored by silhouettes, with pycolmap's stereo_fusion run
on raybundle's own depth maps.

Cameras: the ground truth (templeSR_par.txt through ``raybundle triangulate``) and raybundle's own sparse model
(``raybundle sfm``). The background is black, so each image gives the object's silhouette (grey value above
``SILHOUETTE_THRESHOLD``, the largest connected region, holes closed). Precision: the fraction of fused points
that project inside the silhouette of every image that sees them (their ``fused.ply.vis`` entry) — and, stricter,
of every image whose frame they fall in. Completeness: the fraction of silhouette pixels covered when the fused
points are splatted with radius 2 px into each image, averaged over the images. pycolmap's patch_match_stereo
needs CUDA; it runs only where a GPU is lent.

Usage: RAYBUNDLE_DATASETS=... python benchmarks/mvs.py [--quick] [--skip-sfm] [--render-only]
Writes benchmarks/results/mvs.md and mvs.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import base_environment, datasets_dir, fmt, render_only, write_report

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SILHOUETTE_THRESHOLD = 40  # grey level; the dark cloth behind the temple stays below it (its 90th percentile)
SPLAT_RADIUS = 2
TARGETS = {"precision": 0.97, "completeness": 0.85, "seconds": 120.0, "stretch_seconds": 60.0}


def _cli(args: list[str], threads: int) -> tuple[float, int, str, tuple[float, float, float]]:
    """Run ``raybundle ARGS`` in a fresh process; (wall seconds, exit code, stderr tail, load average before)."""
    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    load = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "raybundle.cli", *args], capture_output=True, text=True, env=env,
                          check=False)
    return time.perf_counter() - t0, proc.returncode, (proc.stdout + proc.stderr)[-2000:], load


def silhouettes(images: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    import cv2

    out = {}
    for name, rgb in images.items():
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        mask = (gray > SILHOUETTE_THRESHOLD).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
        if count > 1:  # the temple is the largest bright region; specks of lit cloth are not
            mask = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
        out[name] = mask.astype(bool)
    return out


def score(points: np.ndarray, visibility: list[np.ndarray] | None, rec, masks: dict[str, np.ndarray]) -> dict:
    """Silhouette precision (by visibility and by frame) and completeness of a cloud in the model ``rec``."""
    import cv2

    ids = rec.registered_image_ids()
    inside_all = np.ones(len(points), dtype=bool)
    inside_vis = np.ones(len(points), dtype=bool)
    completeness = []
    for k, iid in enumerate(ids):
        img = rec.images[iid]
        cam = rec.cameras[img.camera_id]
        fx, fy, cx, cy = cam.params[:4] if cam.model != "SIMPLE_PINHOLE" else (*cam.params[:1], *cam.params)[:4]
        mask = masks[img.name]
        h, w = mask.shape
        pc = img.cam_from_world.apply(points)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(fx * pc[:, 0] / z + cx)
            v = np.rint(fy * pc[:, 1] / z + cy)
        frame = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        ui, vi = np.where(frame, u, 0).astype(int), np.where(frame, v, 0).astype(int)
        ok = mask[vi, ui]
        inside_all &= ~frame | ok
        if visibility is not None:
            sees = np.array([k in vis for vis in visibility]) if len(points) else np.zeros(0, bool)
            inside_vis &= ~(sees & frame) | ok
        cover = np.zeros((h, w), np.uint8)
        for x, y in zip(ui[frame].tolist(), vi[frame].tolist(), strict=True):
            cv2.circle(cover, (x, y), SPLAT_RADIUS, 1, -1)
        completeness.append(float(np.sum(cover.astype(bool) & mask) / max(mask.sum(), 1)))
    return {"points": len(points),
            "precision_visible": float(np.mean(inside_vis)) if visibility is not None and len(points) else None,
            "precision_all_frames": float(np.mean(inside_all)) if len(points) else None,
            "completeness": float(np.mean(completeness)), "completeness_per_image": completeness}


def _visibility_sets(vis: list[np.ndarray]) -> list[set]:
    return [set(v.tolist()) for v in vis]


def evaluate(dense: Path) -> dict:
    """Score the fused cloud of a dense workspace against the silhouettes of its own (undistorted, possibly
    shrunk) images, with its own cameras."""
    from raybundle.io.colmap import read_model
    from raybundle.io.colmap_dense import read_fused_ply, read_visibility
    from raybundle.io.images import read_image

    rec = read_model(dense / "sparse")
    images = {rec.images[i].name: read_image(dense / "images" / rec.images[i].name, grayscale=False)
              for i in rec.registered_image_ids()}
    masks = silhouettes(images)
    points, _, _ = read_fused_ply(dense / "fused.ply")
    vis = _visibility_sets(read_visibility(dense / "fused.ply.vis"))
    return score(points, vis, rec, masks)


def fusion_without_free_space(dense: Path) -> dict:
    """raybundle's fusion of the same depth maps with the free-space check off, in a scratch copy of the workspace
    (the maps are linked, not copied), scored like the main cloud: what the check buys."""
    from raybundle.dense.fusion import FusionOptions, fuse

    scratch = dense.parent / f"{dense.name}_no_free_space"
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir()
    for sub in ("images", "sparse", "stereo"):
        (scratch / sub).symlink_to((dense / sub).resolve(), target_is_directory=True)
    t0 = time.perf_counter()
    summary = fuse(scratch, FusionOptions(free_space_views=0))
    out = {"seconds": time.perf_counter() - t0, **evaluate(scratch)}
    out["points"] = summary.num_points
    shutil.rmtree(scratch, ignore_errors=True)
    return out


def outside_colour(dense: Path) -> dict:
    """The median grey value of the fused points that fail the precision test (outside a silhouette of an image
    that sees them) and of those that pass: the dark cloth under the temple shows as a low value."""
    from raybundle.io.colmap import read_model
    from raybundle.io.colmap_dense import read_fused_ply, read_visibility
    from raybundle.io.images import read_image

    rec = read_model(dense / "sparse")
    ids = rec.registered_image_ids()
    masks = silhouettes({rec.images[i].name: read_image(dense / "images" / rec.images[i].name, grayscale=False)
                         for i in ids})
    points, _, colors = read_fused_ply(dense / "fused.ply")
    vis = read_visibility(dense / "fused.ply.vis")
    entry, image = vis.point_of_entry(), vis.image_indices
    bad = np.zeros(len(points), bool)
    for k, iid in enumerate(ids):
        img = rec.images[iid]
        cam = rec.cameras[img.camera_id]
        fx, fy, cx, cy = cam.params[:4] if cam.model != "SIMPLE_PINHOLE" else (*cam.params[:1], *cam.params)[:4]
        sel = entry[image == k]
        pc = img.cam_from_world.apply(points[sel])
        u = np.clip(np.rint(fx * pc[:, 0] / pc[:, 2] + cx).astype(int), 0, masks[img.name].shape[1] - 1)
        v = np.clip(np.rint(fy * pc[:, 1] / pc[:, 2] + cy).astype(int), 0, masks[img.name].shape[0] - 1)
        bad[sel[~masks[img.name][v, u]]] = True
    grey = colors.astype(float).mean(axis=1)
    return {"failing": int(bad.sum()), "grey_failing": float(np.median(grey[bad])) if bad.any() else None,
            "grey_passing": float(np.median(grey[~bad])) if (~bad).any() else None,
            "dark_failing": float(np.mean(grey[bad] < SILHOUETTE_THRESHOLD)) if bad.any() else None}


def pycolmap_fusion(dense: Path) -> dict:
    """pycolmap.stereo_fusion on raybundle's geometric depth maps (a copy of the workspace's ply left alone)."""
    import pycolmap

    out = dense / "pycolmap_fused.ply"
    load = os.getloadavg()
    t0 = time.perf_counter()
    try:
        rec = pycolmap.stereo_fusion(str(out), str(dense), input_type="geometric", output_type="PLY")
    except Exception as exc:  # report, do not hide: a format disagreement shows here
        return {"error": f"{type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - t0
    pts = np.array([p.xyz for p in rec.points3D.values()]) if rec.num_points3D() else np.zeros((0, 3))
    return {"seconds": seconds, "load": load, "points_xyz": pts}


def scaling(dense: Path) -> list[dict]:
    """Seconds of the photometric pass on one reference image as image size, sources and window change (one
    full-resolution iteration each, no coarse start; fresh maps in a scratch copy of the workspace)."""
    import dataclasses

    from raybundle.dense.patch_match import PatchMatchOptions, patch_match
    from raybundle.dense.undistort import UndistortOptions, undistort
    from raybundle.dense.view_selection import ViewSelectionOptions
    from raybundle.io.colmap import read_model

    rows = []
    base = PatchMatchOptions(num_iterations=1, geom_consistency=False, multi_scale=False)
    variants = [("baseline", {}, None), ("image 320 x 240", {}, 320),
                ("sources 2", {"view_selection": ViewSelectionOptions(num_sources=2)}, None),
                ("sources 8", {"view_selection": ViewSelectionOptions(num_sources=8)}, None),
                ("window radius 3", {"window_radius": 3}, None), ("window radius 7", {"window_radius": 7}, None)]
    for label, change, size in variants:
        scratch = dense.parent / f"{dense.name}_scaling"
        shutil.rmtree(scratch, ignore_errors=True)
        if size is None:
            scratch.mkdir()
            shutil.copytree(dense / "images", scratch / "images")
            shutil.copytree(dense / "sparse", scratch / "sparse")
        else:
            undistort(read_model(dense / "sparse"), dense / "images", scratch, UndistortOptions(max_image_size=size))
        opts = dataclasses.replace(base, **change, image_names=["templeSR0005.png"])
        load = os.getloadavg()
        summary = patch_match(scratch, opts)
        st = summary.images["templeSR0005.png"]
        rows.append({"variant": label, "seconds": st.seconds_photometric, "load": load,
                     "sweeps": summary.seconds.get("sweeps"), "filter": summary.seconds.get("filter")})
        shutil.rmtree(scratch, ignore_errors=True)
    return rows


# Other schedules and filters of the same stage on the ground-truth cameras, each a fresh ``raybundle mvs``: what
# the defaults trade (the full-resolution schedule is the one before the coarse-to-fine default).
VARIANTS = [("two consistent sources (COLMAP's filter)", ["--min-consistent", "2"]),
            ("full resolution, 5 + 2 geometric iterations, two consistent sources",
             ["--no-multi-scale", "--geom-iterations", "2", "--min-consistent", "2"])]


def variants(sparse: Path, data: Path, work: Path, threads: int) -> list[dict]:
    rows = []
    for label, flags in VARIANTS:
        dense = work / "dense_variant"
        shutil.rmtree(dense, ignore_errors=True)
        wall, code, tail, load = _cli(["mvs", str(sparse), "--images", str(data), "-o", str(dense), "--threads",
                                       str(threads), "--quiet", *flags], threads)
        row = {"variant": label, "flags": flags, "mvs_wall_seconds": wall, "load_before": load, "exit": code}
        if code == 0:
            row.update(evaluate(dense))
            row.pop("completeness_per_image", None)
        else:
            row["error"] = tail
        rows.append(row)
        shutil.rmtree(dense, ignore_errors=True)
    return rows


def run(args) -> dict:
    data = datasets_dir("middlebury_templeSparseRing")
    work = Path(args.work)
    if not args.reuse:
        shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    threads = 2
    report = {"environment": base_environment(["numpy", "numba", "opencv-python", "pycolmap"]), "runs": {},
              "targets": TARGETS, "threads": threads}
    models = {"ground-truth cameras": None, "raybundle sfm": None}
    seconds = {}
    previous = json.loads((RESULTS / "mvs.json").read_text()) if args.reuse and (RESULTS / "mvs.json").is_file() \
        else {"runs": {}}
    # Ground-truth cameras: triangulate the points for the fixed cameras, then MVS.
    if args.reuse and (work / "gt_sparse").is_dir():
        code, seconds["ground-truth cameras"] = 0, {k: v for k, v in previous["runs"].get(
            "ground-truth cameras", {}).items() if k.startswith("triangulate")}
    else:
        wall, code, tail, load = _cli(["triangulate", str(data / "templeSR_par.txt"), "--images", str(data), "-o",
                                       str(work / "gt_sparse"), "--threads", str(threads), "--quiet"], threads)
        seconds["ground-truth cameras"] = {"triangulate": wall, "triangulate_load": load}
    if code != 0:
        raise SystemExit(f"triangulate failed ({code}):\n{tail}")
    models["ground-truth cameras"] = work / "gt_sparse"
    if not args.skip_sfm and args.reuse and (work / "sfm" / "sparse" / "0").is_dir():
        models["raybundle sfm"] = work / "sfm" / "sparse" / "0"
        seconds["raybundle sfm"] = {k: v for k, v in previous["runs"].get("raybundle sfm", {}).items()
                                    if k.startswith("sfm")}
    elif not args.skip_sfm:
        wall, code, tail, load = _cli(["sfm", str(data), "-o", str(work / "sfm"), "--threads", str(threads),
                                       "--quiet", "--no-plot"], threads)
        seconds["raybundle sfm"] = {"sfm": wall, "sfm_load": load}
        models["raybundle sfm"] = work / "sfm" / "sparse" / "0" if code == 0 else None
        if code != 0:
            report["runs"]["raybundle sfm"] = {"error": tail}
    for label, sparse in models.items():
        if sparse is None:
            continue
        dense = work / ("dense_gt" if label.startswith("ground") else "dense_sfm")
        extra = ["--max-image-size", "320"] if args.quick else []
        old = previous["runs"].get(label, {})
        if args.reuse and (dense / "report.json").is_file():
            # Score an earlier run's workspace again (e.g. after a change of the scoring), keeping its timings.
            wall, code, load = old.get("mvs_wall_seconds"), 0, old.get("mvs_load_before")
        else:
            wall, code, tail, load = _cli(["mvs", str(sparse), "--images", str(data), "-o", str(dense), "--threads",
                                           str(threads), "--quiet", *extra], threads)
        run_report = {"mvs_wall_seconds": wall, "mvs_load_before": load, "exit": code, **seconds.get(label, {}),
                      "max_image_size": 320 if args.quick else None}
        if code == 0:
            rep = json.loads((dense / "report.json").read_text())
            run_report["stage_seconds"] = rep["seconds"]
            run_report["valid_fraction"] = {n: s.get("valid_fraction_geometric") for n, s in rep["images"].items()}
            run_report["load_after"] = old.get("load_after") if args.reuse else os.getloadavg()
            run_report["raybundle"] = evaluate(dense)
            run_report["free_space_dropped"] = rep["fusion"].get("free_space_dropped")
            run_report["raybundle_no_free_space"] = fusion_without_free_space(dense)
            run_report["failing_points"] = outside_colour(dense)
            fused = pycolmap_fusion(dense)
            if "error" not in fused:
                from raybundle.io.colmap import read_model
                from raybundle.io.images import read_image

                rec = read_model(dense / "sparse")
                masks = silhouettes({rec.images[i].name: read_image(dense / "images" / rec.images[i].name,
                                                                    grayscale=False)
                                     for i in rec.registered_image_ids()})
                pts = fused.pop("points_xyz")
                fused.update(score(pts, None, rec, masks))
            run_report["pycolmap_stereo_fusion"] = fused
            if label.startswith("ground"):
                if not args.quick or args.scaling:
                    run_report["scaling"] = scaling(dense)
                if not args.quick and not args.reuse:
                    run_report["variants"] = variants(sparse, data, work, threads)
        else:
            run_report["error"] = tail
        report["runs"][label] = run_report
    report["gpu"] = "pycolmap patch_match_stereo was not run: it needs CUDA and no GPU machine was lent"
    return report


def render(report: dict) -> str:
    sizes = {r.get("max_image_size") for r in report["runs"].values()}
    size = "640x480" if sizes == {None} else f"640x480 images shrunk to at most {max(s or 0 for s in sizes)} px"
    lines = [f"# Dense MVS: Middlebury templeSparseRing (16 images, {size})", ""]
    env = report.get("environment", {})
    lines.append(f"Machine: {env.get('cpu', '?')}, {report.get('threads')} numba threads; raybundle in fresh "
                 "processes.")
    lines.append("")
    lines.append("| cameras | points | precision (vis) | precision (all frames) | completeness | MVS wall s | "
                 "load before |")
    lines.append("|---|---|---|---|---|---|---|")
    for label, r in report["runs"].items():
        rb = r.get("raybundle", {})
        load = r.get("mvs_load_before")
        lines.append(f"| {label} | {rb.get('points', '—')} | {fmt(rb.get('precision_visible'))} | "
                     f"{fmt(rb.get('precision_all_frames'))} | {fmt(rb.get('completeness'))} | "
                     f"{fmt(r.get('mvs_wall_seconds'), '.1f')} | {fmt(load[0] if load else None, '.1f')} |")
    lines += ["", "Targets: precision ≥ 0.97, completeness ≥ 0.85, all 16 depth maps (both passes) and fusion "
                  "≤ 120 s on 2 cores (stretch 60 s).", ""]
    lines += ["## Seconds per stage (raybundle, from report.json)", "", "| cameras | stage | seconds |",
              "|---|---|---|"]
    for label, r in report["runs"].items():
        for stage, s in (r.get("stage_seconds") or {}).items():
            lines.append(f"| {label} | {stage} | {fmt(s, '.1f')} |")
        for key in ("triangulate", "sfm"):
            if key in r:
                lines.append(f"| {label} | {key} (fresh process) | {fmt(r[key], '.1f')} |")
    lines += ["", "## Fusion of raybundle's depth maps: raybundle against pycolmap stereo_fusion", "",
              "| cameras | fusion | points | precision (all frames) | completeness | seconds |",
              "|---|---|---|---|---|---|"]
    for label, r in report["runs"].items():
        rb, pc = r.get("raybundle", {}), r.get("pycolmap_stereo_fusion", {})
        lines.append(f"| {label} | raybundle | {rb.get('points', '—')} | {fmt(rb.get('precision_all_frames'))} | "
                     f"{fmt(rb.get('completeness'))} | {fmt((r.get('stage_seconds') or {}).get('fusion'), '.1f')} |")
        nf = r.get("raybundle_no_free_space")
        if nf:
            lines.append(f"| {label} | raybundle, free-space check off | {nf.get('points')} | "
                         f"{fmt(nf.get('precision_all_frames'))} | {fmt(nf.get('completeness'))} | "
                         f"{fmt(nf.get('seconds'), '.1f')} |")
        if "error" in pc:
            lines.append(f"| {label} | pycolmap | error: {pc['error'][:80]} | | | |")
        elif pc:
            lines.append(f"| {label} | pycolmap | {pc.get('points')} | {fmt(pc.get('precision_all_frames'))} | "
                         f"{fmt(pc.get('completeness'))} | {fmt(pc.get('seconds'), '.1f')} |")
    for label, r in report["runs"].items():
        if r.get("variants"):
            lines += ["", f"## Other schedules and filters ({label}, fresh processes)", "",
                      "| variant | flags | points | precision (vis) | completeness | MVS wall s | load before |",
                      "|---|---|---|---|---|---|---|"]
            for row in r["variants"]:
                lines.append(f"| {row['variant']} | `{' '.join(row['flags'])}` | {row.get('points', '—')} | "
                             f"{fmt(row.get('precision_visible'))} | {fmt(row.get('completeness'))} | "
                             f"{fmt(row.get('mvs_wall_seconds'), '.1f')} | {fmt(row['load_before'][0], '.1f')} |")
    for label, r in report["runs"].items():
        if r.get("scaling"):
            lines += ["", "## Cost scaling (one reference image, photometric pass, 1 full-resolution iteration; "
                      f"{label})", "",
                      "| variant | seconds | sweeps | filter | load |", "|---|---|---|---|---|"]
            for row in r["scaling"]:
                lines.append(f"| {row['variant']} | {fmt(row['seconds'], '.2f')} | "
                             f"{fmt(row.get('sweeps'), '.2f')} | {fmt(row.get('filter'), '.2f')} | "
                             f"{fmt(row['load'][0], '.1f')} |")
    lines += ["", f"GPU: {report.get('gpu')}.", ""]
    for label, r in report["runs"].items():
        nf, rb, fail = r.get("raybundle_no_free_space"), r.get("raybundle", {}), r.get("failing_points")
        if nf and rb:
            lines.append(f"- {label}: the free-space check dropped {r.get('free_space_dropped')} points; precision "
                         f"(vis) {fmt(nf.get('precision_visible'))} → {fmt(rb.get('precision_visible'))}, "
                         f"completeness {fmt(nf.get('completeness'))} → {fmt(rb.get('completeness'))}.")
        if fail and fail.get("failing"):
            lines.append(f"- {label}: of the {fail['failing']} points outside a silhouette of an image that sees "
                         f"them, {100 * fail['dark_failing']:.0f} % are darker than the silhouette threshold "
                         f"({SILHOUETTE_THRESHOLD}); their median grey is {fail['grey_failing']:.0f} against "
                         f"{fail['grey_passing']:.0f} for the points inside: most are the black cloth under the "
                         "temple, a real surface that the silhouettes count as background.")
    lines.append("")
    if report.get("notes"):
        lines += ["## Notes", "", *[f"- {n}" for n in report["notes"]], ""]
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="images at most 320 px, no scaling runs")
    p.add_argument("--skip-sfm", action="store_true", help="only the ground-truth cameras")
    p.add_argument("--scaling", action="store_true", help="run the cost-scaling variants even with --quick")
    p.add_argument("--work", default=os.path.join(os.environ.get("TMPDIR", "/tmp"), "raybundle_mvs_bench"))
    p.add_argument("--render-only", action="store_true")
    p.add_argument("--reuse", action="store_true", help="score the workspaces an earlier run left in --work again")
    args = p.parse_args()
    if args.render_only:
        return render_only(RESULTS, "mvs", render)
    report = run(args)
    _, md = write_report(RESULTS, "mvs", report, render)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
