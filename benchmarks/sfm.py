"""Incremental SfM: raybundle's pipeline against pycolmap (COLMAP 4.x) with its default options, on the same images.

For each image set both run from the photographs to a sparse model, each run in a fresh Python process as a user
would start it (``python benchmarks/sfm.py --child SPEC.json``), so that imports and raybundle's numba kernel loading
are in the time: raybundle ``reconstruct_images`` (SIFT → exhaustive matching → verification → incremental mapping,
SIMPLE_RADIAL camera from a 1.2 × max(w, h) focal prior, like COLMAP's default; 2 workers) and pycolmap
``extract_features`` + ``match_exhaustive`` + ``incremental_mapping``. Neither gets the calibration. Reported per
set and method: images registered in the largest model, models, points, mean track length, mean reprojection
error, the rotation and camera-centre errors after a robust Sim(3) alignment
(``raybundle.registration.align_and_compare_poses``) against the set's ground truth or reference poses, or against
pycolmap's own model where the set has none; the start-up (process start, imports and numba kernel loads) and the
wall time per stage. Writes benchmarks/results/sfm.md and sfm.json (``--out``).

The datasets are read from the folder named by the environment variable RAYBUNDLE_DATASETS:

    RAYBUNDLE_DATASETS=/path/to/datasets python benchmarks/sfm.py [--sets unityhall,kermit] [--repeats 1]

``--repeats`` defaults to 3 for the small sets and 1 for the large ones (Strecha's 3072 × 2048 photographs, the 80
lego renders, the 51 hotel frames); ``--timeout`` makes a run that takes longer count as failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ENV_VAR = "RAYBUNDLE_DATASETS"
METHODS = ("raybundle", "pycolmap")
NUM_WORKERS = 2
TIME_TARGET = 0.8  # raybundle's total time ≤ this × pycolmap's
SMALL_SET_REPEATS = 3  # default --repeats for sets of at most SMALL_SET_MEGAPIXELS; 1 above
SMALL_SET_MEGAPIXELS = 10.0


# ---------------------------------------------------------------------------------------------------- the sets


def _middlebury(root: Path, names: list[str]) -> dict:
    from raybundle.io.middlebury import read_middlebury_par

    return {n: c.cam_from_world for n, c in read_middlebury_par(root / "middlebury_templeSparseRing" /
                                                                  "templeSR_par.txt").items()}


def _strecha(scene: str):
    def load(root: Path, names: list[str]) -> dict:
        from raybundle.io.strecha import read_strecha_cameras

        return {n: c.cam_from_world for n, c in read_strecha_cameras(root / scene / "gt_dense_cameras").items()}

    return load


def _lego(root: Path, names: list[str]) -> dict:
    from raybundle.io.nerf import read_transforms_json

    frames = read_transforms_json(root / "nerf_synthetic_lego_train" / "transforms_train.json", image_size=(800, 800))
    return {n: f.cam_from_world for n, f in frames.items()}


def _fern(root: Path, names: list[str]) -> dict:
    from raybundle.io.llff import read_llff_poses

    return {n: p.cam_from_world for n, p in read_llff_poses(root / "llff_fern" / "poses_bounds.npy", sorted(names),
                                                            downscale=8).items()}


@dataclass(frozen=True)
class SetSpec:
    """An image set: its folder under RAYBUNDLE_DATASETS, what its poses are compared with (``reference``: a
    label; ``load``: root, image names -> {name: cam_from_world}, or None to compare with pycolmap's model), and
    whether its PNGs have an alpha channel to composite on white before both tools see them."""

    folder: str
    reference: str
    load: object = None
    rgba: bool = False


PYCOLMAP_REFERENCE = "pycolmap's model"
SETS = {
    "unityhall": SetSpec("wpi_rbe549_p3data_unityhall/images", PYCOLMAP_REFERENCE),
    "balbianello": SetSpec("gtsam_balbianello/images", PYCOLMAP_REFERENCE),
    "ET": SetSpec("bundler_ET", PYCOLMAP_REFERENCE),
    "kermit": SetSpec("bundler_kermit", PYCOLMAP_REFERENCE),
    "temple": SetSpec("middlebury_templeSparseRing", "ground truth (Middlebury)", _middlebury),
    "fern": SetSpec("llff_fern/images_8", "LLFF poses (made by COLMAP)", _fern),
    "herzjesu": SetSpec("strecha_Herz-Jesus-P8/images", "ground truth (Strecha)", _strecha("strecha_Herz-Jesus-P8")),
    "entry": SetSpec("strecha_entry-P10/images", "ground truth (Strecha)", _strecha("strecha_entry-P10")),
    "lego": SetSpec("nerf_synthetic_lego_train/train", "ground truth (rendered)", _lego, rgba=True),
    # A telephoto video: 51 frames whose neighbours are less than 1° apart (no metric ground truth).
    "hotel": SetSpec("cmu_hotel_tracked_points/images", PYCOLMAP_REFERENCE),
}


def _fail(message: str) -> SystemExit:
    print(f"sfm.py: error: {message}", file=sys.stderr)
    return SystemExit(2)


def datasets_root() -> Path:
    """The folder RAYBUNDLE_DATASETS names (``_common.datasets_dir``: it exits with a message when unset)."""
    from _common import datasets_dir

    return datasets_dir()


def _copy_images(src: Path, dst: Path, rgba: bool) -> list[str]:
    """Copy just the images (the folders also hold .txt, .camera, ...) so both tools see the same files; RGBA
    renders are composited on white (the NeRF convention) and written as RGB PNGs under the same names."""
    import shutil

    from raybundle.io.images import list_images

    dst.mkdir(parents=True)
    out = []
    for path in list_images(src):
        target = dst / Path(path).name
        if rgba:
            import cv2
            import numpy as np

            im = cv2.imread(path, cv2.IMREAD_UNCHANGED)
            if im.ndim == 3 and im.shape[2] == 4:
                alpha = im[:, :, 3:].astype(np.float32) / 255.0
                im = np.round(im[:, :, :3] * alpha + 255.0 * (1.0 - alpha)).astype(np.uint8)
            if not cv2.imwrite(str(target), im):
                raise OSError(f"cannot write {target}")
        else:
            shutil.copyfile(path, target)
        out.append(str(target))
    return out


# ------------------------------------------------------------------------------------ one run, in a fresh process


class _KernelTimer:
    """Wall time spent in numba's Dispatcher.compile, outermost calls only (summed over threads): loading a cached
    kernel, or compiling one when the cache misses. Counts the kernels loaded from the cache and compiled, nested
    ones (callees compiled with a kernel) included."""

    def __init__(self) -> None:
        import threading

        from numba.core.dispatcher import Dispatcher

        self.seconds = 0.0
        self.loaded = 0
        self.compiled = 0
        self._local = threading.local()
        original = Dispatcher.compile
        timer = self

        def compile(disp, sig):
            outermost = not getattr(timer._local, "depth", 0)
            hits, misses = sum(disp._cache_hits.values()), sum(disp._cache_misses.values())
            timer._local.depth = getattr(timer._local, "depth", 0) + 1
            start = time.perf_counter()
            try:
                return original(disp, sig)
            finally:
                timer._local.depth -= 1
                if outermost:
                    timer.seconds += time.perf_counter() - start
                timer.loaded += sum(disp._cache_hits.values()) - hits
                timer.compiled += sum(disp._cache_misses.values()) - misses

        Dispatcher.compile = compile

    def counts(self) -> dict:
        return {"kernels_loaded": self.loaded, "kernels_compiled": self.compiled}


def _child_raybundle(spec: dict) -> dict:
    t0 = time.time()
    timer = _KernelTimer()  # imports numba's dispatcher (raybundle would import it anyway)
    from raybundle.sfm.pipeline import SfmOptions, reconstruct_images

    t_ready = time.time()
    result = reconstruct_images(spec["images"], SfmOptions(num_workers=NUM_WORKERS), workspace=spec["workspace"])
    t_end = time.time()
    rec = result.mapping.best
    poses = {}
    if rec is not None:
        for i in rec.registered_image_ids():
            pose = rec.images[i].cam_from_world
            poses[rec.images[i].name] = [pose.rotation.tolist(), pose.translation.tolist()]
    return {
        "t_start": t0, "t_ready": t_ready, "t_end": t_end,
        "kernel_load_seconds": timer.seconds, **timer.counts(),
        "registered_images": rec.num_registered_images if rec else 0,
        "num_models": len(result.mapping.models),
        "registered_all_models": sum(m.num_registered_images for m in result.mapping.models),
        "points": rec.num_points if rec else 0,
        "mean_track_length": rec.mean_track_length if rec else None,
        "mean_reprojection_error_px": rec.mean_reprojection_error if rec else None,
        "pairs_tried": result.match_statistics.get("num_pairs_tried"),
        "pairs_verified": result.match_statistics.get("num_pairs_verified"),
        "stages": {"features": result.seconds["features"], "matching + verification": result.seconds["matching"],
                   "mapping": result.seconds["mapping"]},
        "poses": poses,
    }


def _child_pycolmap(spec: dict) -> dict:
    t0 = time.time()
    import pycolmap

    t_ready = time.time()
    work = Path(spec["workspace"])
    db, out = work / "pycolmap.db", work / "pycolmap_sparse"
    out.mkdir(parents=True)
    image_dir = str(Path(spec["images"][0]).parent)
    stages = {}
    t = time.perf_counter()
    pycolmap.extract_features(db, image_dir)
    stages["features"] = time.perf_counter() - t
    t = time.perf_counter()
    pycolmap.match_exhaustive(db)
    stages["matching + verification"] = time.perf_counter() - t
    t = time.perf_counter()
    models = pycolmap.incremental_mapping(db, image_dir, out)
    stages["mapping"] = time.perf_counter() - t
    t_end = time.time()
    res = {"t_start": t0, "t_ready": t_ready, "t_end": t_end, "stages": stages, "num_models": len(models)}
    if not models:
        return {**res, "registered_images": 0, "registered_all_models": 0, "points": 0, "poses": {}}
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    poses = {}
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        pose = image.cam_from_world()
        poses[image.name] = [pose.rotation.matrix().tolist(), list(map(float, pose.translation))]
    return {**res, "registered_images": rec.num_reg_images(),
            "registered_all_models": sum(r.num_reg_images() for r in models.values()),
            "points": rec.num_points3D(), "mean_track_length": rec.compute_mean_track_length(),
            "mean_reprojection_error_px": rec.compute_mean_reprojection_error(), "poses": poses}


def child_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    run = _child_raybundle if spec["method"] == "raybundle" else _child_pycolmap
    result = run(spec)
    Path(spec["result"]).write_text(json.dumps(result))
    return 0


def _numba_cache_files() -> int:
    """How many numba cache index files (*.nbi) raybundle's kernels have on disk now (its __pycache__ folders, or
    NUMBA_CACHE_DIR when set): 0 means the first run compiles every kernel."""
    import importlib.util

    folders = [Path(os.environ["NUMBA_CACHE_DIR"])] if os.environ.get("NUMBA_CACHE_DIR") else [
        Path(p) for p in importlib.util.find_spec("raybundle").submodule_search_locations]
    return sum(1 for f in folders if f.is_dir() for _ in f.rglob("*.nbi"))


def run_method(method: str, images: list[str], work: Path, timeout: float | None) -> dict:
    """One run of ``method`` in a fresh interpreter; seconds from the launch of the process."""
    import subprocess

    spec = {"method": method, "images": images, "workspace": str(work / f"{method}_workspace"),
            "result": str(work / f"{method}_result.json")}
    spec_path = work / f"{method}_spec.json"
    spec_path.write_text(json.dumps(spec))
    cache_files = _numba_cache_files() if method == "raybundle" else None
    launch = time.time()
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(spec_path)],
                          capture_output=True, text=True, timeout=timeout, check=False)
    process_seconds = time.time() - launch
    if proc.returncode != 0:
        print(f"{method} failed (exit code {proc.returncode}):\n{proc.stderr[-3000:]}", file=sys.stderr, flush=True)
        return {"failed": f"exit code {proc.returncode}", "registered_images": 0, "seconds": None, "poses": {}}
    r = json.loads(Path(spec["result"]).read_text())
    startup = r["t_ready"] - launch + r.get("kernel_load_seconds", 0.0)
    seconds = {"start-up": startup, "process start + imports": r["t_ready"] - launch, **r.pop("stages"),
               "total": r["t_end"] - launch, "process": process_seconds}
    if method == "raybundle":
        seconds["kernel loads"] = r["kernel_load_seconds"]
    for key in ("t_start", "t_ready", "t_end", "kernel_load_seconds"):
        r.pop(key, None)
    r["seconds"] = seconds
    if cache_files is not None:
        r["numba_cache_files_before"] = cache_files
    return r


# ---------------------------------------------------------------------------------------------------- evaluation


def _poses(run: dict) -> dict:
    import numpy as np

    from raybundle.geometry.rigid import Rigid3
    from raybundle.io._rotation import nearest_rotation

    return {n: Rigid3(nearest_rotation(np.array(R)), np.array(t)) for n, (R, t) in run.get("poses", {}).items()}


def _pose_metrics(poses: dict, reference: dict | None) -> dict:
    if reference is None or not poses:
        return {}
    from raybundle.errors import DegenerateConfigurationError
    from raybundle.registration.evaluate import align_and_compare_poses

    try:
        cmp = align_and_compare_poses(poses, reference)
    except DegenerateConfigurationError as exc:
        return {"pose_comparison_failed": str(exc)}
    return {"median_rotation_error_deg": cmp.median_rotation_error_deg,
            "median_center_error": cmp.median_center_error,
            "rotation_auc": cmp.rotation_auc(),
            "rotation_errors_deg": {n: float(e) for n, e in zip(cmp.names, cmp.rotation_errors_deg, strict=True)}}


def _median_run(runs: list[dict]) -> dict:
    """The run with the median total time (its other numbers with it: every run of a method gives the same model
    up to RANSAC's seeds); failed runs sort last."""
    return sorted(runs, key=lambda r: r["seconds"]["total"] if r.get("seconds") else float("inf"))[len(runs) // 2]


def _megapixels(images: list[str]) -> float:
    from PIL import Image

    total = 0
    for path in images:
        with Image.open(path) as im:
            total += im.size[0] * im.size[1]
    return total / 1e6


def run_set(name: str, root: Path, repeats: int, megapixels: float, timeout: float | None) -> dict:
    import tempfile

    spec = SETS[name]
    runs: dict[str, list[dict]] = {m: [] for m in METHODS}
    for k in range(repeats):  # interleaved, each repeat starting with the other method, so load hits both alike
        for method in (METHODS if k % 2 == 0 else METHODS[::-1]):
            with tempfile.TemporaryDirectory() as tmp:
                work = Path(tmp)
                images = _copy_images(root / spec.folder, work / "images", spec.rgba)
                runs[method].append(run_method(method, images, work, timeout))
    n = len(images)
    names = [Path(p).name for p in images]
    chosen = {m: _median_run(runs[m]) for m in METHODS}
    if spec.load is None:
        reference = _poses(chosen["pycolmap"]) or None
    else:
        reference = spec.load(root, names)
    for m in METHODS:
        if spec.load is not None or m != "pycolmap":
            chosen[m].update(_pose_metrics(_poses(chosen[m]), reference))
    for m in METHODS:
        for r in runs[m]:
            r.pop("poses", None)
    return {"num_images": n, "num_pairs": n * (n - 1) // 2, "megapixels": megapixels, "reference": spec.reference,
            **chosen,
            "total_seconds_per_run": {m: [r["seconds"]["total"] if r.get("seconds") else None for r in runs[m]]
                                      for m in METHODS},
            "numba_cache_files_before": [r.get("numba_cache_files_before") for r in runs["raybundle"]]}


# ------------------------------------------------------------------------------------------------------- report


def _fmt(value, digits=3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def _slope(xs: list[float], ys: list[float]) -> tuple[float, int] | None:
    """Least-squares slope of log y against log x over the positive pairs, and how many; None below 3 distinct x."""
    import numpy as np

    pts = [(x, y) for x, y in zip(xs, ys, strict=True) if x and y and x > 0 and y > 0]
    if len({x for x, _ in pts}) < 3:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0]), len(pts)


def scaling(report: dict) -> dict:
    """Log-log slopes of stage time against the size of its work, across the sets: features vs megapixels,
    matching + verification vs image pairs, mapping vs images, total vs images."""
    sets = report["sets"].values()
    axes = {"features": "megapixels", "matching + verification": "num_pairs", "mapping": "num_images",
            "total": "num_images"}
    out = {}
    for method in METHODS:
        out[method] = {}
        for stage, axis in axes.items():
            ok = [s for s in sets if s[method].get("seconds")]
            fit = _slope([s[axis] for s in ok], [s[method]["seconds"][stage] for s in ok])
            out[method][stage] = None if fit is None else {"against": axis, "slope": fit[0], "sets": fit[1]}
    return out


AXIS_WORDS = {"megapixels": "megapixels", "num_pairs": "image pairs", "num_images": "images"}


def markdown(report: dict) -> str:
    env = report["environment"]
    lines = ["# Incremental SfM: raybundle vs pycolmap (COLMAP) with default options", "",
             f"- **Date**: {env['date']}", f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, "
             f"{env['memory_gib']:.0f} GiB RAM, {env['os']}; load average at start {env['load_average']}",
             f"- **Versions**: {', '.join(f'{k} {v}' for k, v in env['versions'].items())}; git {env['git_commit']}"
             f"{' (dirty)' if env['git_dirty'] else ''}",
             "- **Setup**: the same copied images for both (the lego renders composited on white, as RGB PNGs); no"
             " calibration given to either (raybundle: SIMPLE_RADIAL, shared camera, focal prior 1.2 × max(w, h); "
             f"pycolmap: its defaults). raybundle `reconstruct_images` with {NUM_WORKERS} workers; pycolmap "
             "`extract_features`, `match_exhaustive`, `incremental_mapping` with default options (all cores). "
             "**Every run is a fresh Python process** (`sfm.py --child`), timed from its launch: *start-up* is "
             "process start and imports (raybundle's pipeline, or pycolmap) plus, for raybundle, the time spent "
             "loading numba kernels from the on-disk cache (or compiling them where it misses) in the main process"
             " during the run, summed over its threads (`reconstruct_images` loads most of them in a background "
             "thread while SIFT runs, so that they overlap the features stage: the start-up column overstates what"
             " they add to the total; worker processes, used for verification from 200 pairs per worker, load theirs "
             "inside the stage times). Process start and imports come before the stages; the kernel loads happen "
             "inside them and are part of their times; the total runs from the launch to the end of mapping and "
             "holds all of it. No untimed warm-up. The numba cache state before each raybundle run is"
             " in the start-up table below. Each method runs the stated number of times per set, interleaved "
             "(alternating which goes first); the table shows the run with the median total time (all totals are "
             "in sfm.json). Fresh workspace and database for each run. Pose errors after a robust Sim(3) alignment"
             " of the camera centres (`raybundle.registration.align_and_compare_poses`) against the set's "
             "*reference* column; where that is pycolmap's model, raybundle is measured against pycolmap's median "
             "run and pycolmap's row has no error. Centre errors are in the reference's units.",
             "", "| set | reference | method | registered (largest model) | models | points | mean track length | "
             "mean reproj. error px | median rot. err ° | median centre err | AUC@5° | start-up s | features s | "
             "matching s | mapping s | total s |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, res in report["sets"].items():
        for method in METHODS:
            r = res[method]
            s = r.get("seconds") or {}
            auc = (r.get("rotation_auc") or {}).get("5")
            ref = "(is the reference)" if method == "pycolmap" and res["reference"] == PYCOLMAP_REFERENCE else \
                res["reference"]
            err = r.get("median_rotation_error_deg")
            err_cell = _fmt(err) if err is not None else ("failed" if r.get("pose_comparison_failed") else "—")
            lines.append(
                f"| {name} ({res['num_images']} images, {res['repeats']} run{'s' if res['repeats'] > 1 else ''}) | "
                f"{ref} | {method} | {r['registered_images']} | "
                f"{_fmt(r.get('num_models'))} | {r.get('points', '—')} | {_fmt(r.get('mean_track_length'))} | "
                f"{_fmt(r.get('mean_reprojection_error_px'))} | {err_cell} | {_fmt(r.get('median_center_error'))} | "
                f"{_fmt(auc)} | " + " | ".join(f"{s[k]:.2f}" if k in s else "—" for k in
                                               ("start-up", "features", "matching + verification", "mapping",
                                                "total")) + " |")
    lines += ["", "raybundle's start-up in detail (seconds; numba cache files present before the run, kernels "
              "loaded from it and compiled in the main process):", "",
              "| set | process start + imports | kernel loads | start-up | cache files before | kernels loaded | "
              "kernels compiled | pycolmap process start + import |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, res in report["sets"].items():
        r, p = res["raybundle"], res["pycolmap"]
        s, ps = r.get("seconds") or {}, p.get("seconds") or {}
        lines.append(f"| {name} | {_fmt(s.get('process start + imports'))} | {_fmt(s.get('kernel loads'))} | "
                     f"{_fmt(s.get('start-up'))} | {_fmt(r.get('numba_cache_files_before'))} | "
                     f"{_fmt(r.get('kernels_loaded'))} | {_fmt(r.get('kernels_compiled'))} | "
                     f"{_fmt(ps.get('process start + imports'))} |")
    lines += ["", f"## Targets (per set: registered in one model ≥ pycolmap's; median rotation error ≤ pycolmap's "
              f"where the reference is not pycolmap's model; total time ≤ {TIME_TARGET:g}× pycolmap's)", "",
              "| set | registered | rotation error | time |", "|---|---|---|---|"]
    for name, res in report["sets"].items():
        rb, pc = res["raybundle"], res["pycolmap"]
        reg = f"{rb['registered_images']} vs {pc['registered_images']} " + (
            "✓" if rb["registered_images"] >= pc["registered_images"] else "✗")
        if "median_rotation_error_deg" in rb and "median_rotation_error_deg" in pc:
            a, b = rb["median_rotation_error_deg"], pc["median_rotation_error_deg"]
            rot = f"{a:.3f}° vs {b:.3f}° " + ("✓" if a <= b else "✗")
        elif res["reference"] == PYCOLMAP_REFERENCE:
            a = rb.get("median_rotation_error_deg")
            rot = "no reference but pycolmap" + (f" (raybundle {a:.3f}° from it)" if a is not None else "")
        else:
            rot = "no comparison (a pose alignment failed)"
        if rb.get("seconds") and pc.get("seconds"):
            ta, tb = rb["seconds"]["total"], pc["seconds"]["total"]
            time_cell = f"{ta:.2f} s vs {tb:.2f} s = {ta / tb:.2f}× " + ("✓" if ta <= TIME_TARGET * tb else "✗")
        else:
            time_cell = "a run failed ✗"
        lines.append(f"| {name} | {reg} | {rot} | {time_cell} |")
    lines += ["", "## How the cost grows with the work", "",
              "| set | images | pairs | megapixels | " + " | ".join(
                  f"{m} {k} s" for m in METHODS for k in ("features", "matching", "mapping")) + " |",
              "|---|---:|---:|---:|" + "---:|" * 6]
    for name, res in report["sets"].items():
        cells = []
        for m in METHODS:
            s = res[m].get("seconds") or {}
            cells += [_fmt(s.get(k)) for k in ("features", "matching + verification", "mapping")]
        lines.append(f"| {name} | {res['num_images']} | {res['num_pairs']} | {res['megapixels']:.1f} | "
                     + " | ".join(cells) + " |")
    lines += ["", "Log-log slopes across the sets above (least squares of log seconds on log size; 1 = linear, "
              "2 = quadratic; fixed costs such as raybundle's kernel loads, inside the stage times, flatten the "
              "slopes of the small sets):", ""]
    for m in METHODS:
        parts = []
        for stage, fit in report["scaling"][m].items():
            if fit is None:
                parts.append(f"{stage}: fewer than 3 sets")
            else:
                parts.append(f"{stage} vs {AXIS_WORDS[fit['against']]} {fit['slope']:.2f}")
        lines.append(f"- {m}: " + "; ".join(parts))
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sets", default=",".join(SETS), help="comma-separated subset of " + ", ".join(SETS))
    p.add_argument("--out", type=Path, default=HERE / "results")
    p.add_argument("--repeats", type=int, default=None,
                   help=f"runs per method and set, the median run is reported (default {SMALL_SET_REPEATS} for "
                        f"sets up to {SMALL_SET_MEGAPIXELS:g} megapixels in all, 1 for larger ones)")
    p.add_argument("--timeout", type=float, default=None, help="seconds after which a run counts as failed")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return child_main(args.child)
    names = [n for n in args.sets.split(",") if n]
    unknown = [n for n in names if n not in SETS]
    if unknown:
        p.error(f"unknown set(s) {', '.join(unknown)}; choose from {', '.join(SETS)}")
    root = datasets_root()
    missing = [f"{n} ({SETS[n].folder})" for n in names if not (root / SETS[n].folder).is_dir()]
    if missing:
        raise _fail(f"{ENV_VAR} has no folder for {', '.join(missing)}")

    import cv2
    import pycolmap

    sys.path.insert(0, str(HERE))
    from _common import base_environment, write_report

    packages = ["raybundle", "numpy", "scipy", "numba", "opencv-python-headless", "pycolmap"]
    environment = base_environment(packages, {"pycolmap": pycolmap.__version__, "cv2": cv2.__version__})
    report = {"repeats": args.repeats, "time_target": TIME_TARGET, "environment": environment, "sets": {}}
    for name in names:
        from raybundle.io.images import list_images

        megapixels = _megapixels(list_images(root / SETS[name].folder))
        repeats = args.repeats or (SMALL_SET_REPEATS if megapixels <= SMALL_SET_MEGAPIXELS else 1)
        res = run_set(name, root, repeats, megapixels, args.timeout)
        res["repeats"] = repeats
        report["sets"][name] = res
        rb, pc = res["raybundle"], res["pycolmap"]
        print(f"{name}: raybundle {rb['registered_images']} images {_fmt((rb.get('seconds') or {}).get('total'))} s;"
              f" pycolmap {pc['registered_images']} images {_fmt((pc.get('seconds') or {}).get('total'))} s",
              flush=True)
    report["scaling"] = scaling(report)
    args.out.mkdir(parents=True, exist_ok=True)
    _, md = write_report(args.out, "sfm", report, markdown, dump=lambda r: json.dumps(r, indent=2, default=float))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
