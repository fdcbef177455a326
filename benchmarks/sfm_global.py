"""The global mapper (``raybundle sfm --mapper global``): alone on synthetic match graphs of growing size, and on real
images against pycolmap's global mapper (GLOMAP) and its incremental mapper on the same matches.

Synthetic part: ``raybundle.synthetic.make_match_graph`` builds a "path" of N images (PINHOLE, f = 800 px, about
60 tracks of 3–15 views started per image, 0.5 px keypoint noise, 0.5° per axis of relative-rotation noise and 5 % of
the pairs given a random rotation); ``global_mapping`` runs on it in a fresh process per size (the graph's
construction is not timed). Reported: registered images, rotation error against the truth after the gauge is fixed
on the first image, seconds per step, seconds per image, and the machine load.

Real part: pycolmap (4.2.1) extracts SIFT features and matches every pair exhaustively into a COLMAP database once
per set (with ``compute_relative_pose``, so that the database holds each verified pair's relative pose). Then, each
in a fresh process, on that same database: raybundle's ``global_mapping`` (keypoints, inlier matches and relative
poses read with pycolmap's ``Database``; the cameras are the database's SIMPLE_RADIAL priors, so no calibration is
given), ``pycolmap.global_mapping`` and ``pycolmap.incremental_mapping``, each with default options. Reported per
mapper: registered images (largest model), the rotation and centre errors after a robust Sim(3) alignment against the
set's ground truth or reference poses (``raybundle.registration.align_and_compare_poses``), the mapping call's
seconds and the process's.

    RAYBUNDLE_DATASETS=/path/to/datasets python benchmarks/sfm_global.py [--sizes 100,250,500,1000,5000]
        [--sets lego,fern] [--timeout 1800]

Writes benchmarks/results/sfm_global.md, sfm_global.json and sfm_global.png (seconds per image against size).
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

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

NAME = "sfm_global"
POINTS_PER_IMAGE = 300  # make_match_graph's: about 60 tracks begin at each image
OUTLIER_PAIRS = 0.05
TIME_TARGET_1000_S = 300.0  # the issue: 1,000 images in at most 5 minutes on 2 cores
REAL_MAPPERS = ("raybundle global", "pycolmap global", "pycolmap incremental")


# ------------------------------------------------------------------------------------------------ synthetic graphs


def _child_synthetic(num_images: int) -> dict:
    import numpy as np

    from raybundle.geometry.rotation import angle_between
    from raybundle.sfm.global_mapper import global_mapping
    from raybundle.sfm.state import MapperImage
    from raybundle.synthetic.match_graph import make_match_graph

    start = time.perf_counter()
    graph = make_match_graph(num_images, POINTS_PER_IMAGE, outlier_pair_fraction=OUTLIER_PAIRS, layout="path")
    build = time.perf_counter() - start
    images = [MapperImage(f"{i:05d}.png", 1, kp) for i, kp in enumerate(graph.keypoints)]
    load_before = os.getloadavg()
    cpu = time.process_time()
    start = time.perf_counter()
    summary = global_mapping({1: graph.camera}, images, graph.matches, graph.relative_poses)
    seconds = time.perf_counter() - start
    cpu_seconds = time.process_time() - cpu
    load_after = os.getloadavg()
    rec = summary.best
    ids = np.array(rec.registered_image_ids()) if rec else np.zeros(0, np.int64)
    err = np.zeros(0)
    if ids.size:
        est = np.stack([rec.images[i].cam_from_world.rotation for i in ids.tolist()])
        true = graph.true_rotations[ids - 1]
        err = np.degrees(angle_between(true @ (true[0].T @ est[0]), est))
    return {"num_images": num_images, "pairs": len(graph.matches),
            "matches": int(sum(len(m) for m in graph.matches.values())),
            "outlier_pairs": len(graph.outlier_pairs), "graph_seconds": build,
            "registered": int(ids.size), "points": rec.num_points if rec else 0,
            "observations": rec.num_observations if rec else 0,
            "mean_reprojection_error_px": rec.mean_reprojection_error if rec else None,
            "median_rotation_error_deg": float(np.median(err)) if err.size else None,
            "max_rotation_error_deg": float(err.max()) if err.size else None,
            "seconds": seconds, "cpu_seconds": cpu_seconds, "steps": summary.seconds, "load_before": load_before,
            "load_after": load_after}


# ------------------------------------------------------------------------------------------------------- real sets


def _child_database(spec: dict) -> dict:
    import pycolmap

    db = spec["database"]
    image_dir = spec["image_dir"]
    start = time.perf_counter()
    pycolmap.extract_features(db, image_dir)
    features = time.perf_counter() - start
    start = time.perf_counter()
    options = pycolmap.TwoViewGeometryOptions()
    options.compute_relative_pose = True
    pycolmap.match_exhaustive(db, verification_options=options)
    matching = time.perf_counter() - start
    return {"features_seconds": features, "matching_seconds": matching}


def _read_database(path: str):
    """raybundle's mapper input from a COLMAP database: cameras, MapperImages (sorted by name), inlier matches and
    relative poses of the verified pairs (pixel centres moved from COLMAP's (0.5, 0.5) to raybundle's (0, 0))."""
    import numpy as np
    import pycolmap

    from raybundle.camera.camera import Camera
    from raybundle.geometry.rigid import Rigid3
    from raybundle.io._rotation import nearest_rotation
    from raybundle.sfm.state import MapperImage

    db = pycolmap.Database.open(path)
    try:
        images = sorted(db.read_all_images(), key=lambda im: im.name)
        index = {im.image_id: k for k, im in enumerate(images)}
        cameras, mapper_images = {}, []
        for im in images:
            if im.camera_id not in cameras:
                cam = db.read_camera(im.camera_id)
                params = np.array(cam.params, dtype=np.float64)
                principal = [k for k, n in enumerate(cam.params_info.split(", ")) if n in ("cx", "cy")]
                params[principal] -= 0.5
                cameras[im.camera_id] = Camera(cam.model.name, params, cam.width, cam.height)
            xy = np.asarray(db.read_keypoints(im.image_id))[:, :2] - 0.5
            mapper_images.append(MapperImage(im.name, im.camera_id, xy))
        pair_ids, geometries = db.read_two_view_geometries()
        matches, poses = {}, {}
        for pair_id, tvg in zip(pair_ids, geometries, strict=True):
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            m = np.asarray(tvg.inlier_matches, dtype=np.int64)
            if len(m) == 0:
                continue
            i, j = index[a], index[b]
            pose = tvg.cam2_from_cam1
            R = nearest_rotation(np.asarray(pose.rotation.matrix()))
            t = np.asarray(pose.translation, dtype=np.float64)
            if i > j:
                i, j, m = j, i, m[:, ::-1]
                R, t = R.T, -R.T @ t
            matches[(i, j)] = np.ascontiguousarray(m)
            if np.linalg.norm(t) > 0 or int(tvg.config) != 0:
                poses[(i, j)] = (Rigid3(R, t), 0.0)
        return cameras, mapper_images, matches, poses
    finally:
        db.close()


def _child_raybundle_global(spec: dict) -> dict:
    t0 = time.time()
    from raybundle.sfm.global_mapper import global_mapping

    start = time.perf_counter()
    cameras, images, matches, poses = _read_database(spec["database"])
    read = time.perf_counter() - start
    start = time.perf_counter()
    summary = global_mapping(cameras, images, matches, poses)
    seconds = time.perf_counter() - start
    rec = summary.best
    out = {"mapping_seconds": seconds, "database_read_seconds": read, "import_seconds": start - read - t0 + 0.0,
           "steps": summary.seconds, "pairs_with_pose": len(poses), "registered": 0, "poses": {}}
    if rec is not None:
        out["registered"] = rec.num_registered_images
        out["points"] = rec.num_points
        out["mean_reprojection_error_px"] = rec.mean_reprojection_error
        out["poses"] = {rec.images[i].name: [rec.images[i].cam_from_world.rotation.tolist(),
                                             rec.images[i].cam_from_world.translation.tolist()]
                        for i in rec.registered_image_ids()}
    return out


def _child_pycolmap(spec: dict, which: str) -> dict:
    import pycolmap

    out_dir = Path(spec["workspace"]) / which.replace(" ", "_")
    out_dir.mkdir(parents=True)
    start = time.perf_counter()
    if which == "pycolmap global":
        models = pycolmap.global_mapping(spec["database"], spec["image_dir"], out_dir)
    else:
        models = pycolmap.incremental_mapping(spec["database"], spec["image_dir"], out_dir)
    seconds = time.perf_counter() - start
    out = {"mapping_seconds": seconds, "num_models": len(models), "registered": 0, "poses": {}}
    if models:
        rec = max(models.values(), key=lambda r: r.num_reg_images())
        out["registered"] = rec.num_reg_images()
        out["points"] = rec.num_points3D()
        out["mean_reprojection_error_px"] = rec.compute_mean_reprojection_error()
        for image_id in rec.reg_image_ids():
            image = rec.image(image_id)
            pose = image.cam_from_world()
            out["poses"][image.name] = [pose.rotation.matrix().tolist(), list(map(float, pose.translation))]
    return out


def child_main(kind: str, arg: str) -> int:
    if kind == "synthetic":
        result = _child_synthetic(int(arg))
        print(json.dumps(result))
        return 0
    spec = json.loads(Path(arg).read_text())
    runners = {"database": _child_database, "raybundle global": _child_raybundle_global,
               "pycolmap global": lambda s: _child_pycolmap(s, "pycolmap global"),
               "pycolmap incremental": lambda s: _child_pycolmap(s, "pycolmap incremental")}
    result = runners[spec["method"]](spec)
    Path(spec["result"]).write_text(json.dumps(result))
    return 0


def _run_child(args: list[str], timeout: float) -> tuple[subprocess.CompletedProcess | None, float, tuple]:
    load = os.getloadavg()
    launch = time.time()
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args], capture_output=True,
                              text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return None, time.time() - launch, load
    return proc, time.time() - launch, load


def run_synthetic(sizes: list[int], timeout: float, after_row=None) -> list[dict]:
    rows = []
    for n in sizes:
        if after_row is not None and rows:
            after_row(rows)
        proc, wall, load = _run_child(["synthetic", str(n)], timeout)
        if proc is None or proc.returncode != 0:
            why = "timed out" if proc is None else f"exit code {proc.returncode}: {proc.stderr[-500:]}"
            print(f"synthetic {n}: failed ({why})", file=sys.stderr, flush=True)
            rows.append({"num_images": n, "failed": why, "process_seconds": wall, "load_before": load})
            continue
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["process_seconds"] = wall
        print(f"synthetic {n}: {row['registered']} registered, {row['seconds']:.1f} s "
              f"({row['seconds'] / n:.3f} s per image, {row['cpu_seconds']:.1f} CPU s), load "
              f"{row['load_before'][0]:.1f}", flush=True)
        rows.append(row)
    return rows


def run_real(name: str, root: Path, timeout: float) -> dict:
    from sfm import SETS, _copy_images, _pose_metrics, _poses

    spec_set = SETS[name]
    work = Path(tempfile.mkdtemp(prefix=f"sfm_global_{name}_"))
    images = _copy_images(root / spec_set.folder, work / "images", spec_set.rgba)
    reference = spec_set.load(root, [Path(p).name for p in images]) if spec_set.load else None
    base = {"database": str(work / "database.db"), "image_dir": str(work / "images"), "workspace": str(work)}
    row = {"set": name, "num_images": len(images), "reference": spec_set.reference, "mappers": {}}
    spec = {**base, "method": "database", "result": str(work / "database.json")}
    (work / "database.spec.json").write_text(json.dumps(spec))
    proc, wall, load = _run_child(["real", str(work / "database.spec.json")], timeout)
    if proc is None or proc.returncode != 0:
        row["failed"] = "the database could not be made"
        return row
    row["database"] = {**json.loads(Path(spec["result"]).read_text()), "load_before": load}
    for method in REAL_MAPPERS:
        spec = {**base, "method": method, "result": str(work / f"{method.replace(' ', '_')}.json")}
        spec_path = work / f"{method.replace(' ', '_')}.spec.json"
        spec_path.write_text(json.dumps(spec))
        proc, wall, load = _run_child(["real", str(spec_path)], timeout)
        if proc is None or proc.returncode != 0:
            why = "timed out" if proc is None else f"exit code {proc.returncode}: {proc.stderr[-500:]}"
            print(f"{name} {method}: failed ({why})", file=sys.stderr, flush=True)
            row["mappers"][method] = {"failed": why, "process_seconds": wall, "load_before": load}
            continue
        result = json.loads(Path(spec["result"]).read_text())
        poses = _poses(result)
        result.pop("poses")
        result.update(_pose_metrics(poses, reference), process_seconds=wall, load_before=load,
                      load_after=os.getloadavg())
        result.pop("rotation_errors_deg", None)
        row["mappers"][method] = result
        print(f"{name} {method}: {result['registered']}/{len(images)} registered, median rotation error "
              f"{result.get('median_rotation_error_deg')}, {result['mapping_seconds']:.1f} s", flush=True)
    return row


# ---------------------------------------------------------------------------------------------------------- report


def _slope(xs: list[float], ys: list[float]) -> float | None:
    """Exponent b of seconds ∝ size^b, by least squares on the logs."""
    import numpy as np

    if len(xs) < 2:
        return None
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def _targets(report: dict):
    from _common import Targets, fmt

    targets = Targets()
    rows = [r for r in report["synthetic"] if "failed" not in r]
    at_1000 = next((r for r in rows if r["num_images"] == 1000), None)
    targets.add("synthetic 1,000 images: mapper ≤ 5 min on 2 cores",
                None if at_1000 is None else at_1000["seconds"] <= TIME_TARGET_1000_S,
                "not run (or not finished)" if at_1000 is None else
                f"{at_1000['seconds']:.0f} s wall, {fmt(at_1000.get('cpu_seconds'), '.0f')} CPU s, load "
                f"{at_1000['load_before'][0]:.1f}")
    sizes = [r["num_images"] for r in rows]
    exponent = _slope(sizes, [r["seconds"] for r in rows])
    cpu_rows = [r for r in rows if r.get("cpu_seconds")]
    cpu_exponent = _slope([r["num_images"] for r in cpu_rows], [r["cpu_seconds"] for r in cpu_rows])
    targets.add("time per image does not grow with model size (seconds ∝ images^b, b ≤ 1.1)",
                None if exponent is None else exponent <= 1.1,
                "—" if exponent is None else f"b = {exponent:.2f} (wall), {fmt(cpu_exponent, '.2f')} (CPU) over "
                f"{', '.join(str(n) for n in sizes)} images")
    for row in report["real"]:
        ours, theirs = row["mappers"].get("raybundle global", {}), row["mappers"].get("pycolmap global", {})
        if "mapping_seconds" not in ours or "mapping_seconds" not in theirs:
            targets.add(f"{row['set']}: global mapper ≤ pycolmap global_mapping's time at no worse accuracy", None,
                        "a run failed")
            continue
        faster = ours["mapping_seconds"] <= theirs["mapping_seconds"]
        e_ours, e_theirs = ours.get("median_rotation_error_deg"), theirs.get("median_rotation_error_deg")
        accurate = (ours["registered"] >= theirs["registered"]
                    and (e_ours is not None and (e_theirs is None or e_ours <= e_theirs)))
        targets.add(f"{row['set']}: global mapper ≤ pycolmap global_mapping's time at no worse accuracy",
                    faster and accurate,
                    f"{ours['mapping_seconds']:.1f} s vs {theirs['mapping_seconds']:.1f} s; registered "
                    f"{ours['registered']} vs {theirs['registered']}; median rotation error "
                    f"{e_ours if e_ours is None else f'{e_ours:.3f}'}° vs "
                    f"{e_theirs if e_theirs is None else f'{e_theirs:.3f}'}°")
    return targets


def render(report: dict) -> str:
    from _common import fmt, machine_line, notes_list, targets_table

    env = report["environment"]
    lines = ["# Global SfM: raybundle's global mapper alone, and against pycolmap's global and incremental mappers",
             "", f"- **Date**: {env['date']}", machine_line(env),
             f"- **Versions**: {', '.join(f'{k} {v}' for k, v in env['versions'].items())}; git {env['git_commit']}",
             "- **Load**: the machine is shared (2 cores, other jobs running): every row gives the 1-minute load "
             "average when it started; timings under a load above 2 are stretched by other processes.",
             *(["- **Partial**: written after each synthetic size; the run had not finished."]
               if report.get("partial") else []), "",
             "## Mapper alone on synthetic match graphs", "",
             f"A path of N images, {POINTS_PER_IMAGE // 5} tracks of 3–15 views started per image, 0.5 px noise, 0.5° "
             f"rotation noise per axis, {OUTLIER_PAIRS:.0%} of the pairs with a random rotation; each size in a fresh "
             "process (numba kernels loaded from the cache). Seconds are the `global_mapping` call's.", "",
             "| images | pairs | matches | registered | median / max rot. err ° | reproj. px | rotation avg. s | "
             "positioning s | BA s | other s | total s | s per image | CPU s | CPU s per image | load at start |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report["synthetic"]:
        if "failed" in r:
            lines.append(f"| {r['num_images']} | — | — | failed: {r['failed'][:60]} | | | | | | | "
                         f"{r['process_seconds']:.0f} | | | | {r['load_before'][0]:.1f} |")
            continue
        steps, cpu = r["steps"], r.get("cpu_seconds")
        ra, gp, ba = (steps.get("rotation averaging", 0.0), steps.get("global positioning", 0.0),
                      steps.get("global BA", 0.0))
        lines.append(f"| {r['num_images']} | {r['pairs']} | {r['matches']} | {r['registered']} | "
                     f"{fmt(r['median_rotation_error_deg'])} / {fmt(r['max_rotation_error_deg'])} | "
                     f"{fmt(r['mean_reprojection_error_px'])} | {ra:.1f} | {gp:.1f} | {ba:.1f} | "
                     f"{r['seconds'] - ra - gp - ba:.1f} | {r['seconds']:.1f} | {r['seconds'] / r['num_images']:.3f} | "
                     f"{fmt(r.get('cpu_seconds'), '.1f')} | {fmt(cpu / r['num_images'] if cpu else None)} | "
                     f"{r['load_before'][0]:.1f} |")
    lines += ["", "![seconds per image against the number of images](sfm_global.png)", "",
              "## Real images: the same COLMAP database for all three mappers", "",
              "pycolmap's SIFT and exhaustive matching made one database per set (times below); each mapper then ran "
              "on it in a fresh process with default options. Errors after a robust Sim(3) alignment against the "
              "set's reference poses. *mapping s* is the mapping call (raybundle: `global_mapping`, after reading "
              "the database); *process s* includes start-up and imports.", "",
              "| set | mapper | registered | median rot. err ° | median centre err | points | reproj. px | "
              "mapping s | process s | load at start |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in report["real"]:
        db = row.get("database", {})
        label = (f"{row['set']} ({row['num_images']} images; vs {row['reference']}; database: features "
                 f"{fmt(db.get('features_seconds'), '.0f')} s, matching {fmt(db.get('matching_seconds'), '.0f')} s)")
        for method in REAL_MAPPERS:
            m = row["mappers"].get(method, {"failed": row.get("failed", "not run")})
            if "failed" in m:
                lines.append(f"| {label} | {method} | failed: {m['failed'][:80]} | | | | | | | |")
                continue
            lines.append(f"| {label} | {method} | {m['registered']} | {fmt(m.get('median_rotation_error_deg'))} | "
                         f"{fmt(m.get('median_center_error'), '.4f')} | {m.get('points', '—')} | "
                         f"{fmt(m.get('mean_reprojection_error_px'))} | {m['mapping_seconds']:.1f} | "
                         f"{m['process_seconds']:.1f} | {m['load_before'][0]:.1f} |")
    lines += ["", *targets_table(report["targets"], 300), "", *notes_list(report["notes"], 600), ""]
    return "\n".join(lines)


def _plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")  # a script, not library code
    import matplotlib.pyplot as plt
    from _common import save_figure

    rows = [r for r in report["synthetic"] if "failed" not in r]
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    n = [r["num_images"] for r in rows]
    ax.plot(n, [r["seconds"] / r["num_images"] for r in rows], "o-", label="total")
    for step in ("rotation averaging", "global positioning", "global BA"):
        ax.plot(n, [r["steps"].get(step, 0.0) / r["num_images"] for r in rows], ".--", label=step)
    ax.set_xscale("log")
    ax.set_xlabel("images")
    ax.set_ylabel("seconds per image")
    ax.set_title("raybundle global mapper, synthetic match graphs")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100,250,500,1000,5000")
    parser.add_argument("--sets", default="lego,fern", help="sets of benchmarks/sfm.py SETS ('' for none)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per child process")
    parser.add_argument("--keep", choices=["synthetic", "real"], default=None,
                        help="keep that part of the existing sfm_global.json instead of running it (two parts can run "
                             "in separate invocations)")
    parser.add_argument("--out", default=str(HERE / "results"))
    parser.add_argument("--child", nargs=2, metavar=("KIND", "ARG"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child_main(*args.child)
    from _common import base_environment, datasets_dir, write_report

    env = base_environment(["numpy", "scipy", "numba", "pycolmap"])
    sets = [s for s in args.sets.split(",") if s] if args.keep != "real" else []
    sizes = [int(s) for s in args.sizes.split(",") if s] if args.keep != "synthetic" else []
    root = datasets_dir() if sets else None
    out = Path(args.out)

    def write(synthetic: list[dict], real: list[dict], partial: bool) -> None:
        if args.keep:  # read just before writing, so that a part run beside this one is kept
            saved = out / f"{NAME}.json"
            previous = json.loads(saved.read_text()) if saved.exists() else {"synthetic": [], "real": []}
            synthetic = previous["synthetic"] if args.keep == "synthetic" else synthetic
            real = previous["real"] if args.keep == "real" else real
        report = {"environment": env, "synthetic": synthetic, "real": real, "partial": partial, "notes": NOTES}
        report["targets"] = _targets(report)
        _plot(report, out / f"{NAME}.png")
        write_report(out, NAME, report, render)

    synthetic = run_synthetic(sizes, args.timeout, after_row=lambda rows: write(rows, [], True))
    real = [run_real(name, root, args.timeout) for name in sets]
    write(synthetic, real, False)
    print(f"wrote {out / NAME}.md")
    return 0


NOTES = ["raybundle's global mapper takes the verified pairs' relative rotations from the database (COLMAP's "
         "compute_relative_pose) and its own positioning, started from the centres chained along the spanning tree "
         "of the pairs; pycolmap's global mapper decomposes the same two-view geometries itself.",
         "CPU s is the mapping process's CPU time (all its threads; above the wall time where the large "
         "adjustments run on both cores). Each row gives the load average at its start: where it is above 2, other "
         "jobs stretched the wall time, the CPU time much less.",
         "Rotation errors are measured after aligning the first camera only, so on a path of images they include "
         "the drift along it."]


if __name__ == "__main__":
    sys.exit(main())
