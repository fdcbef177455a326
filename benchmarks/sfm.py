"""Incremental SfM: raybundle's pipeline against pycolmap (COLMAP 4.x) with its default options, on the same images.

For each image set both run from the photographs to a sparse model on the same 2 cores, one after the other in
this process: raybundle ``reconstruct_images`` (SIFT → exhaustive matching → verification → incremental mapping,
SIMPLE_RADIAL camera from a 1.2 × max(w, h) focal prior, like COLMAP's default) and pycolmap
``extract_features`` + ``match_exhaustive`` + ``incremental_mapping``. Neither gets the calibration. Reported:
images registered (largest model), points, mean track length, mean reprojection error, and where the data have
ground-truth poses (templeSparseRing) the rotation and camera-centre errors after a robust Sim(3) alignment and
the AUC of the rotation errors at 5°; wall time per stage. Writes benchmarks/results/sfm.md and sfm.json.

    python benchmarks/sfm.py [--sets unityhall,temple,balbianello] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import _atomic_write_text, base_environment  # noqa: E402

DATASETS = HERE.parent.parent / "shared" / "datasets"
SETS = {
    "unityhall": ("wpi_rbe549_p3data_unityhall/images", None),
    "temple": ("middlebury_templeSparseRing", "middlebury_templeSparseRing/templeSR_par.txt"),
    "balbianello": ("gtsam_balbianello/images", None),
}


def _copy_images(src: Path, dst: Path) -> list[str]:
    """Copy just the images (the folders also hold .key.gz, .txt, ...) so both tools see the same files."""
    from raybundle.io.images import list_images

    dst.mkdir(parents=True)
    out = []
    for path in list_images(src):
        target = dst / Path(path).name
        shutil.copyfile(path, target)
        out.append(str(target))
    return out


def _pose_metrics(poses: dict, reference: dict | None) -> dict:
    if reference is None:
        return {}
    from raybundle.registration.evaluate import align_and_compare_poses

    cmp = align_and_compare_poses(poses, reference)
    return {"median_rotation_error_deg": cmp.median_rotation_error_deg,
            "median_center_error": cmp.median_center_error,
            "rotation_auc": cmp.rotation_auc(),
            "rotation_errors_deg": [float(e) for e in cmp.rotation_errors_deg]}


def run_raybundle(images: list[str], work: Path, reference: dict | None) -> dict:
    from raybundle.sfm.pipeline import SfmOptions, reconstruct_images

    start = time.perf_counter()
    result = reconstruct_images(images, SfmOptions(num_workers=2), workspace=str(work / "rb_workspace"))
    total = time.perf_counter() - start
    rec = result.mapping.best
    poses = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()} if rec else {}
    return {
        "registered_images": rec.num_registered_images if rec else 0,
        "num_models": len(result.mapping.models),
        "registered_all_models": sum(m.num_registered_images for m in result.mapping.models),
        "points": rec.num_points if rec else 0,
        "mean_track_length": rec.mean_track_length if rec else None,
        "mean_reprojection_error_px": rec.mean_reprojection_error if rec else None,
        "seconds": {"features": result.seconds["features"], "matching + verification": result.seconds["matching"],
                    "mapping": result.seconds["mapping"], "total": total},
        **_pose_metrics(poses, reference),
    }


def run_pycolmap(images: list[str], work: Path, reference: dict | None) -> dict:
    import pycolmap

    from raybundle.geometry.rigid import Rigid3

    db = work / "pycolmap.db"
    out = work / "pycolmap_sparse"
    out.mkdir()
    image_dir = str(Path(images[0]).parent)
    seconds = {}
    start = time.perf_counter()
    pycolmap.extract_features(db, image_dir)
    seconds["features"] = time.perf_counter() - start
    t = time.perf_counter()
    pycolmap.match_exhaustive(db)
    seconds["matching + verification"] = time.perf_counter() - t
    t = time.perf_counter()
    models = pycolmap.incremental_mapping(db, image_dir, out)
    seconds["mapping"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - start
    if not models:
        return {"registered_images": 0, "num_models": 0, "seconds": seconds}
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    poses = {}
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        pose = image.cam_from_world()
        poses[image.name] = Rigid3(pose.rotation.matrix(), np.asarray(pose.translation))
    return {
        "registered_images": rec.num_reg_images(),
        "num_models": len(models),
        "registered_all_models": sum(r.num_reg_images() for r in models.values()),
        "points": rec.num_points3D(),
        "mean_track_length": rec.compute_mean_track_length(),
        "mean_reprojection_error_px": rec.compute_mean_reprojection_error(),
        "seconds": seconds,
        **_pose_metrics(poses, reference),
    }


def _median_run(runs: list[dict]) -> dict:
    """The run with the median total time (its other numbers with it: every run of a method gives the same model
    up to RANSAC's seeds)."""
    return sorted(runs, key=lambda r: r["seconds"]["total"])[len(runs) // 2]


def _reference(par: str | None) -> dict | None:
    if par is None:
        return None
    from raybundle.io.middlebury import read_middlebury_par

    return {name: cam.cam_from_world for name, cam in read_middlebury_par(DATASETS / par).items()}


def _fmt(value, digits=3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def markdown(report: dict) -> str:
    env = report["environment"]
    lines = ["# Incremental SfM: raybundle vs pycolmap (COLMAP) with default options", "",
             f"- **Date**: {env['date']}", f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, "
             f"{env['memory_gib']:.0f} GiB RAM, {env['os']}; load average at start {env['load_average']}",
             f"- **Versions**: {', '.join(f'{k} {v}' for k, v in env['versions'].items())}; git {env['git_commit']}"
             f"{' (dirty)' if env['git_dirty'] else ''}",
             "- **Setup**: the same copied images for both; no calibration given to either (raybundle: "
             "SIMPLE_RADIAL, shared camera, focal prior 1.2 × max(w, h); pycolmap: its defaults). raybundle "
             "`reconstruct_images` with 2 workers (threads for short feature runs, verification in-process below "
             "200 pairs per worker); pycolmap "
             "`extract_features`, `match_exhaustive`, `incremental_mapping` with default options (all cores). "
             f"Each method runs {report['repeats']} times per set, interleaved; the table shows the run with the "
             "median total time (all totals are in sfm.json). Fresh workspace and database for each run, after one "
             "untimed raybundle run on two images (it loads "
             f"the cached numba kernels: {report['warm_up_seconds']:.1f} s in this process). Errors against ground "
             "truth after a robust Sim(3) "
             "alignment of the camera centres (`raybundle.registration.align_and_compare_poses`).",
             "", "| set | method | registered (largest model) | models | points | mean track length | "
             "mean reproj. error px | median rot. err ° | median centre err | AUC@5° | features s | "
             "matching s | mapping s | total s |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, res in report["sets"].items():
        for method in ("raybundle", "pycolmap"):
            r = res[method]
            s = r["seconds"]
            auc = r.get("rotation_auc", {}).get("5") if r.get("rotation_auc") else None
            lines.append(f"| {name} ({res['num_images']} images) | {method} | {r['registered_images']} | "
                         f"{r.get('num_models')} | {r.get('points', '—')} | {_fmt(r.get('mean_track_length'))} | "
                         f"{_fmt(r.get('mean_reprojection_error_px'))} | {_fmt(r.get('median_rotation_error_deg'))} |"
                         f" {_fmt(r.get('median_center_error'))} | {_fmt(auc)} | {s['features']:.2f} | "
                         f"{s['matching + verification']:.2f} | {s['mapping']:.2f} | {s['total']:.2f} |")
    lines += ["", "## Targets (per set: registered ≥ pycolmap's; median rotation error ≤ pycolmap's where there "
              "is ground truth; total time ≤ pycolmap's)", "", "| set | registered | rotation error | time |",
              "|---|---|---|---|"]
    for name, res in report["sets"].items():
        rb, pc = res["raybundle"], res["pycolmap"]
        reg = f"{rb['registered_images']} vs {pc['registered_images']} " + (
            "✓" if rb["registered_images"] >= pc["registered_images"] else "✗")
        if "median_rotation_error_deg" in rb and "median_rotation_error_deg" in pc:
            a, b = rb["median_rotation_error_deg"], pc["median_rotation_error_deg"]
            rot = f"{a:.3f}° vs {b:.3f}° " + ("✓" if a <= b else "✗")
        else:
            rot = "no ground truth"
        ta, tb = rb["seconds"]["total"], pc["seconds"]["total"]
        time_cell = f"{ta:.2f} s vs {tb:.2f} s = {ta / tb:.2f}× " + ("✓" if ta <= tb else "✗")
        lines.append(f"| {name} | {reg} | {rot} | {time_cell} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sets", default=",".join(SETS), help="comma-separated subset of " + ", ".join(SETS))
    p.add_argument("--out", type=Path, default=HERE / "results")
    p.add_argument("--repeats", type=int, default=3, help="runs per method and set; the median run is reported")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    import cv2
    import pycolmap

    # One untimed run on two images first, as the other benchmarks warm up: it loads raybundle's cached numba
    # kernels (about 1 s of a cold process; pycolmap is compiled ahead of time) and pycolmap's database code.
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        warm = _copy_images(DATASETS / SETS["unityhall"][0], Path(tmp) / "images")[:2]
        run_raybundle(warm, Path(tmp), None)
        warm_up_seconds = time.perf_counter() - start
    packages = ["raybundle", "numpy", "scipy", "numba", "opencv-python-headless", "pycolmap"]
    environment = base_environment(packages, {"pycolmap": pycolmap.__version__, "cv2": cv2.__version__})
    report = {"warm_up_seconds": warm_up_seconds, "repeats": args.repeats, "environment": environment, "sets": {}}
    for name in args.sets.split(","):
        folder, par = SETS[name]
        reference = _reference(par)
        runs = {"raybundle": [], "pycolmap": []}
        for _ in range(args.repeats):  # interleaved, so that a burst of load hits both alike
            for method, fn in (("raybundle", run_raybundle), ("pycolmap", run_pycolmap)):
                with tempfile.TemporaryDirectory() as tmp:
                    work = Path(tmp)
                    images = _copy_images(DATASETS / folder, work / "images")
                    runs[method].append(fn(images, work, reference))
        rb, pc = (_median_run(runs[m]) for m in ("raybundle", "pycolmap"))
        report["sets"][name] = {"num_images": len(images), "raybundle": rb, "pycolmap": pc,
                                "total_seconds_per_run": {m: [r["seconds"]["total"] for r in v]
                                                          for m, v in runs.items()}}
        print(f"{name}: raybundle {rb['registered_images']} images {rb['seconds']['total']:.1f} s; pycolmap "
              f"{pc['registered_images']} images {pc['seconds']['total']:.1f} s", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(args.out / "sfm.json", json.dumps(report, indent=2, default=float))
    _atomic_write_text(args.out / "sfm.md", markdown(report))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
