"""Scaling SfM: exhaustive against retrieval pairs, beside pycolmap's exhaustive + incremental and its global mapper;
and the image stages on a Dask LocalCluster against the in-process pool.

Part ``sfm`` (per set, each run a fresh Python process as a user would start it, timed from its launch):
raybundle ``reconstruct_images`` with ``matcher="exhaustive"`` and with ``matcher="retrieval"`` (K = 20), 2 workers,
writing its COLMAP database; pycolmap ``extract_features`` + ``match_exhaustive`` + ``incremental_mapping``, then
``global_mapping`` on the same database. Reported: pairs matched and verified, the share of exhaustive's verified
pairs that retrieval keeps, registered images, median rotation error after a robust Sim(3) alignment against the
ground truth (lego) or against pycolmap's incremental model (hotel, which has none), time per stage, peak resident
memory per stage (``raybundle._resources.stage_peak``, the main process; the worker processes' largest peak apart),
and the load average at the start and end of each run. raybundle's own global mapper (``--mapper global``) is set
against ``global_mapping`` in ``sfm_global.md`` (``benchmarks/sfm_global.py``), not here.

Part ``dask``: ``extract_features`` + retrieval pairs + ``match_images`` on the lego renders, once with the
in-process pool (2 workers) and once on a ``LocalCluster`` of 2 single-threaded workers (``raybundle.cluster``),
each in a fresh process; the keypoints and verified matches of the two are compared.

    RAYBUNDLE_DATASETS=/path/to/datasets python benchmarks/sfm_scale.py [--sets lego,hotel] [--parts sfm,dask]

Each part's results are merged into benchmarks/results/sfm_scale.json, and sfm_scale.md is rendered from it
(``--render-only`` renders again without running).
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

NAME = "sfm_scale"
NUM_WORKERS = 2
NUM_NEIGHBORS = 20
SETS = {
    "lego": ("nerf_synthetic_lego_train/train", True, "ground truth (rendered)"),
    "hotel": ("cmu_hotel_tracked_points/images", False, "pycolmap's incremental model"),
    "unityhall": ("wpi_rbe549_p3data_unityhall/images", False, "pycolmap's incremental model"),  # a smoke test
}
METHODS = ("raybundle exhaustive", "raybundle retrieval", "pycolmap exhaustive")
RECALL_TARGET = 0.95
# A verified pair with at least this many inliers (twice the verification's minimum of 15) is a strong one: the
# retrieval analysis reports how many of those it keeps beside the share of all verified pairs.
STRONG_PAIR_INLIERS = 30
TIME_TARGET = 0.5
ROTATION_TARGET = 1.10


# ------------------------------------------------------------------------------------------ runs (fresh processes)


def _child_raybundle(spec: dict) -> dict:
    t0 = time.time()
    from raybundle._resources import children_peak_rss_mb
    from raybundle.sfm.pipeline import SfmOptions, reconstruct_images

    t_ready = time.time()
    options = SfmOptions(num_workers=NUM_WORKERS, matcher=spec["matcher"], num_neighbors=NUM_NEIGHBORS,
                         max_num_features=spec["max_features"])
    result = reconstruct_images(spec["images"], options, workspace=spec["workspace"],
                                database=str(Path(spec["workspace"]) / "database.db"))
    t_end = time.time()
    rec = result.mapping.best
    verified = _verified_pairs(Path(spec["workspace"]) / "database.db")
    return {"t_start": t0, "t_ready": t_ready, "t_end": t_end,
            "registered_images": rec.num_registered_images if rec else 0,
            "points": rec.num_points if rec else 0,
            "pairs_tried": result.match_statistics["num_pairs_tried"],
            "pairs_verified": result.match_statistics["num_pairs_verified"], "verified_pairs": verified,
            "stages": {"features": result.seconds["features"],
                       "pair selection": result.seconds.get("matching/pair selection", 0.0),
                       "matching + verification": result.seconds["matching"]
                       - result.seconds.get("matching/pair selection", 0.0),
                       "mapping": result.seconds["mapping"]},
            "peak_rss_mb": {**result.peak_rss_mb, "workers": children_peak_rss_mb()},
            "poses": _poses_of(rec, lambda im: im.cam_from_world, lambda iid: rec.images[iid],
                               rec.registered_image_ids() if rec else [])}


def _verified_pairs(db_path: Path) -> list[list[str]]:
    """The verified pairs of a database (ours or pycolmap's) as sorted [name1, name2], sorted."""
    import sqlite3

    con = sqlite3.connect(db_path)
    try:
        names = dict(con.execute("SELECT image_id, name FROM images"))
        out = []
        for pair_id, rows, config in con.execute("SELECT pair_id, rows, config FROM two_view_geometries"):
            a, b = divmod(int(pair_id), 2147483647)
            if rows and config >= 2:
                out.append(sorted((names[a], names[b])))
        return sorted(out)
    finally:
        con.close()


def _poses_of(rec, pose_of, image_of, ids) -> dict:
    poses = {}
    for iid in ids:
        im = image_of(iid)
        pose = pose_of(im)
        poses[im.name] = [pose.rotation.tolist(), pose.translation.tolist()]
    return poses


def _child_pycolmap(spec: dict) -> dict:
    t0 = time.time()
    import pycolmap

    from raybundle._resources import stage_peak

    t_ready = time.time()
    work = Path(spec["workspace"])
    work.mkdir(parents=True, exist_ok=True)
    db = work / "database.db"
    image_dir = str(Path(spec["images"][0]).parent)
    stages, peaks, results = {}, {}, {}
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = spec["max_features"]
    for stage, call in (("features", lambda: pycolmap.extract_features(db, image_dir,
                                                                       extraction_options=extraction)),
                        ("matching + verification", lambda: pycolmap.match_exhaustive(db)),
                        ("mapping", lambda: pycolmap.incremental_mapping(db, image_dir, _mkdir(work / "inc"))),
                        ("global mapping", lambda: pycolmap.global_mapping(db, image_dir, _mkdir(work / "glob")))):
        t = time.perf_counter()
        with stage_peak() as peak:
            results[stage] = call()
        stages[stage] = time.perf_counter() - t
        peaks[{"matching + verification": "matching"}.get(stage, stage)] = peak.mb
    t_end = time.time()
    names = [Path(p).name for p in spec["images"]]
    verified = _verified_pairs(db)

    def best(models):
        return max(models.values(), key=lambda r: r.num_reg_images()) if models else None

    def summary(rec):
        if rec is None:
            return {"registered_images": 0, "points": 0, "poses": {}}
        poses = {}
        for image_id in rec.reg_image_ids():
            image = rec.image(image_id)
            pose = image.cam_from_world()
            poses[image.name] = [pose.rotation.matrix().tolist(), list(map(float, pose.translation))]
        return {"registered_images": rec.num_reg_images(), "points": rec.num_points3D(), "poses": poses}

    n = len(names)
    return {"t_start": t0, "t_ready": t_ready, "t_end": t_end, "stages": stages, "peak_rss_mb": peaks,
            "pairs_tried": n * (n - 1) // 2, "pairs_verified": len(verified), "verified_pairs": verified,
            **summary(best(results["mapping"])), "global": summary(best(results["global mapping"]))}


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def _child_dask(spec: dict) -> dict:
    t0 = time.time()
    import numpy as np

    from raybundle.features.extract import extract_features
    from raybundle.features.retrieval import RetrievalOptions, retrieval_pairs
    from raybundle.features.verify import match_images

    engine = None
    t_ready = time.time()
    stages = {}
    if spec["workers"]:
        from raybundle.cluster import ClusterOptions, open_engine

        t = time.perf_counter()
        engine = open_engine(ClusterOptions(workers=spec["workers"]))
        stages["cluster start"] = time.perf_counter() - t
    try:
        t = time.perf_counter()
        from raybundle.features.detect import FeatureOptions

        features = extract_features(spec["images"], FeatureOptions(max_num_features=spec["max_features"]),
                                    workspace=spec["workspace"], num_workers=NUM_WORKERS, engine=engine)
        stages["features"] = time.perf_counter() - t
        t = time.perf_counter()
        pairs = retrieval_pairs([im.keypoints.descriptors for im in features.images],
                                RetrievalOptions(num_neighbors=NUM_NEIGHBORS))
        stages["pair selection"] = time.perf_counter() - t
        t = time.perf_counter()
        graph = match_images(features, pairs, cameras=[im.camera_prior() for im in features.images],
                             num_workers=NUM_WORKERS, num_threads=NUM_WORKERS, engine=engine)
        stages["matching + verification"] = time.perf_counter() - t
    finally:
        if engine is not None:
            engine.close()
    digest = {"keypoints": [len(im.keypoints) for im in features.images],
              "keypoint_checksum": float(sum(float(np.abs(im.keypoints.xy).sum()) for im in features.images)),
              "verified": {f"{i}-{j}": int(vp.num_inliers) for (i, j), vp in graph.pairs.items()},
              "inlier_checksum": int(sum(int(vp.matches.sum()) for vp in graph.pairs.values()))}
    return {"t_start": t0, "t_ready": t_ready, "t_end": time.time(), "stages": stages, "pairs": len(pairs),
            **digest}


def child_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    run = {"raybundle": _child_raybundle, "pycolmap": _child_pycolmap, "dask": _child_dask}[spec["kind"]]
    Path(spec["result"]).write_text(json.dumps(run(spec)))
    return 0


def run_child(spec: dict, work: Path, timeout: float | None) -> dict:
    spec = {**spec, "result": str(work / "result.json")}
    spec_path = work / "spec.json"
    spec_path.write_text(json.dumps(spec))
    load_before = os.getloadavg()
    launch = time.time()
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(spec_path)],
                          capture_output=True, text=True, timeout=timeout, check=False)
    if proc.returncode != 0:
        print(f"{spec['kind']} failed (exit code {proc.returncode}):\n{proc.stderr[-3000:]}", file=sys.stderr,
              flush=True)
        return {"failed": f"exit code {proc.returncode}: {proc.stderr[-300:]}", "load": [load_before]}
    r = json.loads(Path(spec["result"]).read_text())
    r["seconds"] = {"process start + imports": r.pop("t_ready") - launch, **r.pop("stages"),
                    "total": r.pop("t_end") - launch}
    r.pop("t_start", None)
    r["load"] = [load_before, os.getloadavg()]
    return r


# ------------------------------------------------------------------------------------------------ the parts


def _images(name: str, work: Path) -> list[str]:
    from _common import datasets_dir
    from sfm import _copy_images

    folder, rgba, _ = SETS[name]
    return _copy_images(datasets_dir() / folder, work / "images", rgba)


def _reference(name: str, names: list[str], pycolmap_run: dict):
    if name == "lego":
        from _common import datasets_dir
        from sfm import _lego

        return _lego(datasets_dir(), names)
    from sfm import _poses

    return _poses(pycolmap_run) or None


def retrieval_analysis(db_path: Path, ks=(10, 20, 30, 40)) -> dict:
    """What retrieval could keep of exhaustive's verified pairs, from exhaustive's database: for each K, the share
    that ``retrieval_pairs`` keeps (the descriptors as stored, so the same codebook and VLAD as a run) and the
    share that a perfect ranking keeps (each image's K partners with the most verified inliers, the union of
    both directions): the ceiling of any pair selection with K neighbours an image."""
    import numpy as np

    from raybundle.features.retrieval import RetrievalOptions, retrieval_pairs
    from raybundle.io.database import MatchDatabase

    with MatchDatabase(db_path) as db:
        images = sorted(db.read_images(), key=lambda im: im.name)
        index = {im.image_id: k for k, im in enumerate(images)}
        descriptors = [db.read_descriptors(im.image_id) for im in images]
        geometries = db.read_two_view_geometries()
    n = len(images)
    inliers = np.zeros((n, n))
    for (a, b), g in geometries.items():
        if g.configuration.value != "degenerate" and len(g.matches):
            inliers[index[a], index[b]] = inliers[index[b], index[a]] = len(g.matches)
    truth = {(i, j) for i, j in zip(*np.nonzero(np.triu(inliers)), strict=True)}
    rows = []
    for k in ks:
        chosen = {tuple(p) for p in retrieval_pairs(descriptors, RetrievalOptions(num_neighbors=k)).tolist()}
        best = np.argsort(-inliers, axis=1, kind="stable")[:, :k]
        ideal = {tuple(sorted((i, int(j)))) for i in range(n) for j in best[i] if inliers[i, j] > 0}
        kept = chosen & truth
        # What the missed pairs are worth: the share kept of the pairs with at least STRONG_PAIR_INLIERS inliers,
        # and of all verified inliers (a pair that barely verifies adds little to the model).
        strong = {p for p in truth if inliers[p] >= STRONG_PAIR_INLIERS}
        rows.append({"k": k, "pairs": len(chosen), "kept": len(kept) / max(len(truth), 1),
                     "ceiling": len(ideal & truth) / max(len(truth), 1),
                     "kept_strong": len(kept & strong) / max(len(strong), 1), "strong": len(strong),
                     "kept_inliers": float(sum(inliers[p] for p in kept) / max(sum(inliers[p] for p in truth), 1)),
                     "missed_inliers_median": float(np.median([inliers[p] for p in truth - kept]))
                     if truth - kept else None})
    partners = (inliers > 0).sum(axis=1)
    weak = np.sort(inliers[np.triu(inliers) > 0])
    return {"verified": len(truth), "rows": rows, "partners_median": float(np.median(partners)),
            "partners_max": int(partners.max()) if n else 0, "images_over_20": int((partners > 20).sum()),
            "inliers_median": float(np.median(weak)) if len(weak) else None}


def run_sfm_part(sets: list[str], timeout: float | None, max_features: int) -> dict:
    from sfm import _pose_metrics, _poses

    out = {}
    for name in sets:
        runs, analysis = {}, None
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            images = _images(name, work)
            for method in METHODS:
                kind, _, matcher = method.partition(" ")
                run_dir = work / method.replace(" ", "_")
                run_dir.mkdir()
                spec = {"kind": kind, "images": images, "workspace": str(run_dir / "ws"), "matcher": matcher,
                        "max_features": max_features}
                print(f"{name}: {method} ...", file=sys.stderr, flush=True)
                runs[method] = run_child(spec, run_dir, timeout)
                print(f"{name}: {method}: {runs[method].get('seconds', {}).get('total')} s", file=sys.stderr,
                      flush=True)
                if method == "raybundle exhaustive" and "failed" not in runs[method]:
                    analysis = retrieval_analysis(run_dir / "ws" / "database.db")
        names = [Path(p).name for p in images]
        reference = _reference(name, names, runs["pycolmap exhaustive"])
        for method, r in runs.items():
            if "failed" in r:
                continue
            if name == "lego" or not method.startswith("pycolmap"):
                r.update(_pose_metrics(_poses(r), reference))
            if method.startswith("pycolmap") and r.get("global"):
                r["global"].update(_pose_metrics(_poses(r["global"]), reference) if name == "lego" else {})
                r["global"].pop("poses", None)
        exhaustive = {tuple(p) for p in runs["raybundle exhaustive"].get("verified_pairs", [])}
        retrieved = {tuple(p) for p in runs["raybundle retrieval"].get("verified_pairs", [])}
        for r in runs.values():
            r.pop("poses", None)
            r.pop("rotation_errors_deg", None)
            r.pop("verified_pairs", None)
        out[name] = {"num_images": len(images), "reference": SETS[name][2], "runs": runs, "analysis": analysis,
                     "retrieval_keeps": len(exhaustive & retrieved) / len(exhaustive) if exhaustive else None,
                     "retrieval_kept_pairs": len(exhaustive & retrieved), "exhaustive_verified": len(exhaustive)}
    return out


def run_dask_part(timeout: float | None, max_features: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        images = _images("lego", work)
        for label, workers in (("in-process pool (2 workers)", 0), ("Dask LocalCluster (2 workers)", 2)):
            run_dir = work / f"dask{workers}"
            run_dir.mkdir()
            spec = {"kind": "dask", "images": images, "workspace": str(run_dir / "ws"), "workers": workers,
                    "max_features": max_features}
            print(f"dask: {label} ...", file=sys.stderr, flush=True)
            out[label] = run_child(spec, run_dir, timeout)
    a, b = out.values()
    same = all(k in a and k in b and a[k] == b[k] for k in ("keypoints", "keypoint_checksum", "verified",
                                                            "inlier_checksum"))
    for r in out.values():
        r.pop("verified", None)
        r.pop("keypoints", None)
    return {"runs": out, "identical": same}


# ---------------------------------------------------------------------------------------------------- report


def _f(x, spec=".3g"):
    from _common import fmt

    return fmt(x, spec)


def _mib(peak):
    """A stage's peak in MiB: the pipeline's per-stage record (``StagePeak.as_dict``: the main process's peak) or
    a plain number (pycolmap's runs, older results)."""
    return peak.get("process") if isinstance(peak, dict) else peak


def render(report: dict) -> str:
    from _common import machine_line, targets_table

    env = report["environment"]
    lines = ["# SfM at scale: retrieval pairs, the match database, Dask", "",
             f"- **Date**: {env['date']}", machine_line(env),
             f"- **Versions**: {', '.join(f'{k} {v}' for k, v in env['versions'].items() if v)}; git "
             f"{env['git_commit']}",
             "- **Setup**: " + " ".join(__doc__.split("\n\n")[1].split()),
             f"- **Keypoints**: at most {report.get('max_features')} SIFT keypoints per image for both tools "
             "(`--max-features`; fewer than the defaults, 8192, so that the runs fit a shared 2-core machine).", "",
             "Each row is one fresh process; *load* is the 1-minute load average at its start → end (2 cores shared "
             "with other work: timings are disturbed, compare ratios within a set).", ""]
    targets = []
    sets = report.get("sfm", {})
    if sets:
        lines += ["## SfM", "", "| set | method | pairs matched | pairs verified | registered | median rot. err ° "
                  "| start-up s | features s | database + pair selection s | matching + verification s | mapping s "
                  "| total s | peak RSS MiB (features / matching / mapping) | load |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"]
        for name, s in sets.items():
            for method, r in s["runs"].items():
                if "failed" in r:
                    lines.append(f"| {name} ({s['num_images']}) | {method} | failed: {r['failed'][:80]} "
                                 "| | | | | | | | | | | |")
                    continue
                sec, mem = r["seconds"], r.get("peak_rss_mb", {})
                rot = r.get("median_rotation_error_deg")
                lines.append(
                    f"| {name} ({s['num_images']}) | {method} | {r['pairs_tried']} | {r['pairs_verified']} | "
                    f"{r['registered_images']} | {_f(rot) if rot is not None else 'reference'} | "
                    f"{_f(sec['process start + imports'])} | {_f(sec.get('features'))} | "
                    f"{_f(sec.get('pair selection'))} | {_f(sec.get('matching + verification'))} | "
                    f"{_f(sec.get('mapping'))} | {_f(sec['total'] - sec.get('global mapping', 0.0))} | "
                    f"{' / '.join(_f(_mib(mem.get(k)), '.0f') for k in ('features', 'matching', 'mapping'))} | "
                    f"{' → '.join(_f(x[0], '.1f') for x in r['load'])} |")
                if r.get("global"):
                    g = r["global"]
                    grot = g.get("median_rotation_error_deg")
                    lines.append(f"| {name} ({s['num_images']}) | pycolmap global_mapping (same database) | "
                                 f"| | {g['registered_images']} | {_f(grot) if grot is not None else '—'} | | | | | "
                                 f"{_f(sec.get('global mapping'))} | | "
                                 f"{_f(_mib(mem.get('global mapping')), '.0f')} | |")
            lines.append("")
            if s.get("note"):
                lines += [f"{name}: {s['note']}.", ""]
        lines += ["| set | exhaustive's verified pairs | kept by retrieval (K = 20) | share |", "|---|---:|---:|---:|"]
        for name, s in sets.items():
            lines.append(f"| {name} | {s['exhaustive_verified']} | {s['retrieval_kept_pairs']} | "
                         f"{_f(100 * s['retrieval_keeps'] if s['retrieval_keeps'] is not None else None, '.1f')}% |")
        lines.append("")
        for name, s in sets.items():
            a = s.get("analysis")
            if not a:
                continue
            lines += [f"{name}: what a selection of K neighbours an image keeps of exhaustive's {a['verified']} "
                      f"verified pairs (from exhaustive's database, in-process). *Ceiling*: a perfect ranking, each "
                      f"image's K partners with the most verified inliers. An image has a median of "
                      f"{_f(a['partners_median'])} verified partners (at most {a['partners_max']}; "
                      f"{a['images_over_20']} images have more than 20), and a verified pair a median of "
                      f"{_f(a['inliers_median'])} inliers.", "",
                      f"*Strong*: the pairs with at least {STRONG_PAIR_INLIERS} verified inliers; *inliers*: the share "
                      "of all verified inliers in the kept pairs; *missed*: the median inliers of the verified pairs "
                      "that retrieval did not select.", "",
                      "| K | pairs selected | kept by retrieval | ceiling | kept of the strong pairs | kept of the "
                      "inliers | missed pairs' median inliers |", "|---:|---:|---:|---:|---:|---:|---:|"]
            lines += [f"| {r['k']} | {r['pairs']} | {100 * r['kept']:.1f} % | {100 * r['ceiling']:.1f} % | "
                      + (f"{100 * r['kept_strong']:.1f} % of {r['strong']} | {100 * r['kept_inliers']:.1f} % | "
                         f"{_f(r['missed_inliers_median'])} |" if "kept_strong" in r else
                         "not measured (an older run) | — | — |") for r in a["rows"]]
            lines.append("")
        for name, s in sets.items():
            ex, rt, pc = (s["runs"].get(m, {}) for m in METHODS)
            if any("failed" in r for r in (ex, rt, pc)):
                continue
            keep = s["retrieval_keeps"]
            targets.append({"target": f"{name}: retrieval K = 20 keeps ≥ 95 % of exhaustive's verified pairs",
                            "status": "met" if keep is not None and keep >= RECALL_TARGET else "not met",
                            "detail": f"{s['retrieval_kept_pairs']} of {s['exhaustive_verified']} "
                                      f"({_f(100 * keep, '.1f')} %)"})
            targets.append({"target": f"{name}: retrieval registers the images exhaustive registers",
                            "status": "met" if rt["registered_images"] >= ex["registered_images"] else "not met",
                            "detail": f"{rt['registered_images']} vs {ex['registered_images']}"})
            t_rt = rt["seconds"]["total"]
            t_pc = pc["seconds"]["total"] - pc["seconds"].get("global mapping", 0.0)
            same = rt["registered_images"] >= pc["registered_images"]
            targets.append({"target": f"{name}: retrieval + incremental ≤ 0.5× pycolmap exhaustive's time at the "
                                      "same registered count",
                            "status": "met" if same and t_rt <= TIME_TARGET * t_pc else "not met",
                            "detail": f"{_f(t_rt)} s vs {_f(t_pc)} s = {_f(t_rt / t_pc)}×; registered "
                                      f"{rt['registered_images']} vs {pc['registered_images']}"})
            r_rt, r_pc = rt.get("median_rotation_error_deg"), pc.get("median_rotation_error_deg")
            if r_rt is not None and r_pc is not None:
                targets.append({"target": f"{name}: rotation error within 10 % of pycolmap exhaustive's",
                                "status": "met" if r_rt <= ROTATION_TARGET * r_pc else "not met",
                                "detail": f"{_f(r_rt)}° vs {_f(r_pc)}°"})
    dask = report.get("dask")
    if dask:
        lines += ["## Dask: features + retrieval pairs + matching of the lego renders", "",
                  "| engine | cluster start s | features s | pair selection s | matching + verification s | "
                  "total s | load |", "|---|---:|---:|---:|---:|---:|---|"]
        for label, r in dask["runs"].items():
            if "failed" in r:
                lines.append(f"| {label} | failed: {r['failed'][:80]} | | | | | |")
                continue
            sec = r["seconds"]
            lines.append(f"| {label} | {_f(sec.get('cluster start'))} | {_f(sec['features'])} | "
                         f"{_f(sec['pair selection'])} | {_f(sec['matching + verification'])} | "
                         f"{_f(sec['total'])} | {' → '.join(_f(x[0], '.1f') for x in r['load'])} |")
        lines += ["", f"Same keypoints and the same verified matches in both: **{dask['identical']}**.", ""]
    if targets:
        lines += targets_table(targets, 300)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from _common import base_environment, render_only, write_report

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", default="lego,hotel")
    parser.add_argument("--parts", default="sfm,dask")
    parser.add_argument("--timeout", type=float, default=None)
    parser.add_argument("--max-features", type=int, default=2048,
                        help="SIFT keypoints per image, for both tools (default 2048: the machine is shared)")
    parser.add_argument("--out", type=Path, default=HERE / "results")
    parser.add_argument("--render-only", action="store_true")
    parser.add_argument("--child")
    args = parser.parse_args(argv)
    if args.child:
        return child_main(args.child)
    if args.render_only:
        return render_only(args.out, NAME, render)
    previous = args.out / f"{NAME}.json"
    report = json.loads(previous.read_text()) if previous.is_file() else {}
    report["environment"] = base_environment(["numpy", "scipy", "opencv-python-headless", "pycolmap", "dask",
                                              "distributed"])
    parts = args.parts.split(",")
    if "sfm" in parts:
        report.setdefault("sfm", {}).update(run_sfm_part(args.sets.split(","), args.timeout, args.max_features))
    if "dask" in parts:
        report["dask"] = run_dask_part(args.timeout, args.max_features)
    report["max_features"] = args.max_features
    write_report(args.out, NAME, report, render)
    print(f"wrote {args.out / (NAME + '.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
