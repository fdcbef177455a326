"""SIFT features and descriptor matching: raybundle's keypoint counts and extraction time against pycolmap's, and
the matcher against the numpy matcher it replaced.

Features: per image set, raybundle ``extract_features`` (default ``FeatureOptions``: OpenCV SIFT at COLMAP's
thresholds, adaptive threshold, one scale space per image) and the previous defaults (contrastThreshold 0.04, no
adaptive threshold) against pycolmap ``extract_features`` (COLMAP's SIFT, its defaults), all with every core, on
the same copied images; keypoints per image from pycolmap's database. Each method runs ``--repeats`` times,
interleaved, in this process (the fastest run is reported), and once more in a fresh Python process, timed from
outside (interpreter start and imports included).

Matching: ms per pair at 8192 × 8192 RootSIFT descriptors from the Strecha images (3072 × 2048), for the numpy
matcher of raybundle 0.1.0 (copied below as ``old_match_descriptors``), the brute-force path of the new one
(``prefilter_dim=0``) and the prefiltered path, standalone (``match_descriptors``: the basis per call) and prepared
(``match_prepared``: as ``match_images`` runs it). CPU time of the calling thread with BLAS on one thread (the
fair measure on a loaded machine) and wall time with BLAS's default threads, interleaved, the fastest of
``--repeats``. Then the wall time of exhaustive matching over the 8 Herz-Jesus images (28 pairs, no verification):
the old matcher pair by pair against ``match_images`` in one thread and in one thread per core.
Agreement: every pair of the unityhall and temple sets matched by both matchers, |new ∩ old| / |old| and / |new|.

Writes benchmarks/results/features.md and features.json.

    python benchmarks/features.py [--sets unityhall,temple,kermit,fern] [--repeats 3] [--skip-matching]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import REPO, base_environment, datasets_dir, write_report  # noqa: E402

DATASETS = datasets_dir()  # $RAYBUNDLE_DATASETS; exits with a message when it is unset
SETS = {
    "unityhall": REPO / "data" / "unityhall",
    "temple": DATASETS / "middlebury_templeSparseRing",
    "kermit": DATASETS / "bundler_kermit",
    "fern": DATASETS / "llff_fern" / "images_8",
}
# Pairs of 8192-keypoint images: two overlapping pairs per building and one pair of different buildings.
BIG_PAIRS = [("strecha_Herz-Jesus-P8", 0, "strecha_Herz-Jesus-P8", 1),
             ("strecha_Herz-Jesus-P8", 1, "strecha_Herz-Jesus-P8", 2),
             ("strecha_entry-P10", 0, "strecha_entry-P10", 1),
             ("strecha_Herz-Jesus-P8", 0, "strecha_entry-P10", 0)]


def old_match_descriptors(d1, d2, ratio: float = 0.8, block_size: int = 2048) -> np.ndarray:
    """raybundle 0.1.0's ``match_descriptors`` (commit 7487e69) with mutual=True and no max_distance, verbatim but
    for the option handling: one float32 product per block of 2048 rows, then numpy passes over it."""
    a = np.ascontiguousarray(d1, dtype=np.float32)
    b = np.ascontiguousarray(d2, dtype=np.float32)
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        return np.zeros((0, 2), dtype=np.int64)
    na2 = np.einsum("ij,ij->i", a, a)
    nb2 = np.einsum("ij,ij->i", b, b)
    unit = bool(np.all(np.abs(na2 - 1) < 1e-3) and np.all(np.abs(nb2 - 1) < 1e-3))
    best = np.empty(n, dtype=np.int64)
    best_d2 = np.empty(n, dtype=np.float32)
    second_d2 = np.full(n, np.inf, dtype=np.float32)
    col_best_d2 = np.full(m, np.inf, dtype=np.float32)
    rows_all = np.arange(min(block_size, n))
    for start in range(0, n, block_size):
        stop = min(start + block_size, n)
        rows = rows_all[:stop - start]
        D = (-2.0 * a[start:stop]) @ b.T
        if not unit:
            D += nb2[None, :]
            D += na2[start:stop, None]
        np.minimum(col_best_d2, D.min(axis=0), out=col_best_d2)
        i_best = np.argmin(D, axis=1)
        best[start:stop] = i_best
        best_d2[start:stop] = D[rows, i_best]
        if m > 1:
            D[rows, i_best] = np.inf
            second_d2[start:stop] = D.min(axis=1)
    keep_mutual = best_d2 <= col_best_d2[best]
    offset = np.float32(2.0) if unit else np.float32(0.0)
    best_d2 = np.maximum(best_d2 + offset, 0.0)
    second_d2 = np.maximum(second_d2 + offset, 0.0)
    keep = best_d2 < np.float32(ratio) ** 2 * second_d2
    if m == 1:
        keep[:] = True
    keep &= keep_mutual
    i = np.flatnonzero(keep)
    _, first = np.unique(best[i], return_index=True)
    i = np.sort(i[first])
    return np.column_stack([i, best[i]]).astype(np.int64)


def _copy_images(src: Path, dst: Path) -> list[str]:
    from raybundle.io.images import list_images

    dst.mkdir(parents=True)
    out = []
    for path in list_images(src):
        target = dst / Path(path).name
        shutil.copyfile(path, target)
        out.append(str(target))
    return out


def _raybundle(paths: list[str], options) -> tuple[list[int], float]:
    from raybundle.features.extract import extract_features

    start = time.perf_counter()
    fs = extract_features(paths, options)
    return fs.num_keypoints, time.perf_counter() - start


def _pycolmap(paths: list[str], work: Path) -> tuple[list[int], float]:
    import pycolmap

    db = work / f"db{time.perf_counter_ns()}.db"
    start = time.perf_counter()
    pycolmap.extract_features(db, str(Path(paths[0]).parent))
    seconds = time.perf_counter() - start
    with pycolmap.Database.open(db) as d:
        counts = {im.name: d.read_keypoints(im.image_id).shape[0] for im in d.read_all_images()}
    return [counts[Path(p).name] for p in paths], seconds


_FRESH = {
    "raybundle": "import sys; from raybundle.features.extract import extract_features; "
                 "from raybundle.io.images import list_images; extract_features(list_images(sys.argv[1]))",
    "pycolmap": "import sys, pycolmap; pycolmap.extract_features(sys.argv[2], sys.argv[1])",
}


def _fresh(method: str, folder: Path, work: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", _FRESH[method], str(folder), str(work / f"fresh{time.perf_counter_ns()}.db")],
                   check=True, env=env, capture_output=True)
    return time.perf_counter() - start


def bench_features(names: list[str], repeats: int) -> dict:
    from raybundle.features.detect import FeatureOptions
    from raybundle.io.images import read_image

    old = FeatureOptions(peak_threshold=0.04, min_num_features=0)
    out = {}
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            paths = _copy_images(SETS[name], work / "images")
            runs = {"raybundle": [], "raybundle 0.04": [], "pycolmap": []}
            for _ in range(repeats):  # interleaved, so that a burst of load hits all alike
                runs["raybundle"].append(_raybundle(paths, FeatureOptions()))
                runs["raybundle 0.04"].append(_raybundle(paths, old))
                runs["pycolmap"].append(_pycolmap(paths, work))
            fresh = {m: _fresh(m, work / "images", work) for m in ("raybundle", "pycolmap")}
            h, w = read_image(paths[0]).shape
        res = {"num_images": len(paths), "size": f"{w}×{h}"}
        for method, rs in runs.items():
            counts = rs[0][0]
            res[method] = {"keypoints_median": float(np.median(counts)), "keypoints_min": int(min(counts)),
                           "keypoints_max": int(max(counts)), "keypoints_per_image": counts,
                           "seconds": min(r[1] for r in rs), "seconds_per_run": [r[1] for r in rs],
                           "fresh_process_seconds": fresh.get(method)}
        out[name] = res
        print(f"{name}: raybundle {res['raybundle']['keypoints_median']:.0f} keypoints "
              f"{res['raybundle']['seconds']:.2f} s; pycolmap {res['pycolmap']['keypoints_median']:.0f} "
              f"{res['pycolmap']['seconds']:.2f} s", flush=True)
    return out


def _timed(fn, blas_threads: int | None) -> tuple[float, float]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(blas_threads):
        # The calling thread's CPU time: the process's would count BLAS workers that still spin after a call on
        # several threads.
        wall, cpu = time.perf_counter(), time.thread_time()
        fn()
        return time.perf_counter() - wall, time.thread_time() - cpu


def bench_matching(repeats: int) -> dict:
    from raybundle.features.detect import FeatureOptions, detect_features
    from raybundle.features.match import (
        MatchOptions,
        PreparedDescriptors,
        descriptor_basis,
        match_descriptors,
        match_prepared,
    )
    from raybundle.io.images import list_images, read_image

    cache = {}

    def descriptors(folder: str, k: int) -> np.ndarray:
        if (folder, k) not in cache:
            path = list_images(DATASETS / folder / "images")[k]
            cache[(folder, k)] = detect_features(read_image(path), FeatureOptions()).descriptors
        return cache[(folder, k)]

    pairs = {}
    for f1, k1, f2, k2 in BIG_PAIRS:
        a, b = descriptors(f1, k1), descriptors(f2, k2)
        basis = descriptor_basis([a, b])
        p1, p2 = PreparedDescriptors.of(a, basis), PreparedDescriptors.of(b, basis)
        variants = {"old (numpy)": lambda a=a, b=b: old_match_descriptors(a, b),
                    "new brute force": lambda a=a, b=b: match_descriptors(a, b, MatchOptions(prefilter_dim=0)),
                    "new standalone": lambda a=a, b=b: match_descriptors(a, b),
                    "new prepared": lambda p1=p1, p2=p2: match_prepared(p1, p2, MatchOptions())}
        for fn in variants.values():
            fn()  # compiled and warm
        times = {v: {"cpu_1_thread": [], "wall_default_threads": []} for v in variants}
        for _ in range(repeats):
            for v, fn in variants.items():
                times[v]["cpu_1_thread"].append(_timed(fn, 1)[1])
                times[v]["wall_default_threads"].append(_timed(fn, None)[0])
        old, new = (set(map(tuple, f().tolist())) for f in (variants["old (numpy)"], variants["new standalone"]))
        name = f"{f1.split('_')[1]} {k1} – {f2.split('_')[1]} {k2}"
        pairs[name] = {"keypoints": [len(a), len(b)], "matches_old": len(old), "matches_new": len(new),
                       "agreement_old": len(old & new) / max(1, len(old)),
                       "agreement_new": len(old & new) / max(1, len(new)),
                       "ms": {v: {k: 1000 * min(t) for k, t in d.items()} for v, d in times.items()}}
        print(f"{name}: " + ", ".join(f"{v} {1000 * min(d['cpu_1_thread']):.0f} ms" for v, d in times.items()),
              flush=True)
    stage = _matching_stage(descriptors, repeats)
    agreement = {}
    for set_name in ("unityhall", "temple"):
        descs = [detect_features(read_image(p)).descriptors for p in list_images(SETS[set_name])]
        both = n_old = n_new = 0
        for i in range(len(descs)):
            for j in range(i + 1, len(descs)):
                old = set(map(tuple, old_match_descriptors(descs[i], descs[j]).tolist()))
                new = set(map(tuple, match_descriptors(descs[i], descs[j]).tolist()))
                both, n_old, n_new = both + len(old & new), n_old + len(old), n_new + len(new)
        agreement[set_name] = {"pairs": len(descs) * (len(descs) - 1) // 2,
                               "keypoints_median": float(np.median([len(d) for d in descs])),
                               "matches_old": n_old, "matches_new": n_new,
                               "agreement_old": both / max(1, n_old), "agreement_new": both / max(1, n_new)}
    return {"pairs_8192": pairs, "stage": stage, "agreement": agreement}


def _matching_stage(descriptors, repeats: int) -> dict:
    """Wall time of exhaustive matching (no verification) over Herz-Jesus-P8: the old matcher pair by pair, and
    ``match_images`` in one thread and in one thread per core."""
    from raybundle.features.pairs import exhaustive_pairs
    from raybundle.features.verify import MatchImagesOptions, match_images
    from raybundle.scene.keypoints import Keypoints

    folder = "strecha_Herz-Jesus-P8"
    descs = [descriptors(folder, k) for k in range(8)]
    kps = [Keypoints(np.zeros((len(d), 2)), np.ones(len(d)), np.zeros(len(d)), d) for d in descs]
    pairs = exhaustive_pairs(len(descs))
    skip = MatchImagesOptions(min_num_matches=10 ** 9)  # matching only: every pair stops before verification
    cores = os.cpu_count() or 1
    variants = {"old (numpy), pair by pair": lambda: [old_match_descriptors(descs[i], descs[j]) for i, j in pairs],
                "match_images, 1 thread": lambda: match_images(kps, pairs, skip),
                f"match_images, {cores} threads": lambda: match_images(kps, pairs, skip, num_threads=cores)}
    times = {v: [] for v in variants}
    for _ in range(repeats):
        for v, fn in variants.items():
            start = time.perf_counter()
            fn()
            times[v].append(time.perf_counter() - start)
    print("matching stage: " + ", ".join(f"{v} {min(t):.1f} s" for v, t in times.items()), flush=True)
    return {"set": folder, "images": len(descs), "pairs": len(pairs), "keypoints": [len(d) for d in descs],
            "seconds": {v: min(t) for v, t in times.items()}, "seconds_per_run": times}


def markdown(report: dict) -> str:
    env = report["environment"]
    lines = ["# SIFT features and matching", "",
             f"- **Date**: {env['date']}", f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, "
             f"{env['memory_gib']:.0f} GiB RAM, {env['os']}; load average at start {env['load_average']}",
             f"- **Versions**: {', '.join(f'{k} {v}' for k, v in env['versions'].items())}; git {env['git_commit']}"
             f"{' (dirty)' if env['git_dirty'] else ''}",
             "- **Setup**: see the docstring of benchmarks/features.py. Times are the fastest of "
             f"{report['repeats']} interleaved runs in this process; \"fresh\" is one run in a new Python process "
             "(start and imports included).", ""]
    if report.get("features"):
        lines += ["## Keypoints per image and extraction time", "",
                  "| set | method | keypoints median (min–max) | s per set | ms per image | fresh process s |",
                  "|---|---|---:|---:|---:|---:|"]
        for name, res in report["features"].items():
            for method in ("raybundle", "raybundle 0.04", "pycolmap"):
                r = res[method]
                fresh = r["fresh_process_seconds"]
                label = {"raybundle 0.04": "raybundle, previous defaults (0.04)"}.get(method, method)
                lines.append(f"| {name} ({res['num_images']} × {res['size']}) | {label} | "
                             f"{r['keypoints_median']:.0f} ({r['keypoints_min']}–{r['keypoints_max']}) | "
                             f"{r['seconds']:.2f} | {1000 * r['seconds'] / res['num_images']:.0f} | "
                             f"{'—' if fresh is None else f'{fresh:.2f}'} |")
    if report.get("matching"):
        m = report["matching"]
        lines += ["", "## Matching at 8192 × 8192 RootSIFT (ms per pair)", "",
                  "CPU ms of the calling thread with BLAS on one thread / wall ms with BLAS's default threads; "
                  "ratio = old ÷ new, CPU.", "",
                  "| pair | matches old / new | agreement | old (numpy) | new brute force | new standalone | "
                  "new prepared | ratio standalone | ratio prepared |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, r in m["pairs_8192"].items():
            ms = r["ms"]
            cells = [f"{ms[v]['cpu_1_thread']:.0f} / {ms[v]['wall_default_threads']:.0f}"
                     for v in ("old (numpy)", "new brute force", "new standalone", "new prepared")]
            old = ms["old (numpy)"]["cpu_1_thread"]
            lines.append(f"| {name} | {r['matches_old']} / {r['matches_new']} | "
                         f"{100 * r['agreement_old']:.2f} % / {100 * r['agreement_new']:.2f} % | "
                         + " | ".join(cells) + f" | {old / ms['new standalone']['cpu_1_thread']:.2f}× | "
                         f"{old / ms['new prepared']['cpu_1_thread']:.2f}× |")
        st = m["stage"]
        old_s = st["seconds"]["old (numpy), pair by pair"]
        lines += ["", f"## Exhaustive matching of {st['set']} ({st['images']} images × 8192 keypoints, "
                  f"{st['pairs']} pairs, no verification): wall s, BLAS's default threads", "",
                  "| matcher | s | per pair ms | old ÷ this |", "|---|---:|---:|---:|"]
        for v, sec in st["seconds"].items():
            lines.append(f"| {v} | {sec:.1f} | {1000 * sec / st['pairs']:.0f} | {old_s / sec:.2f}× |")
        lines += ["", "## Agreement with the old matcher on whole sets (default features, every pair)", "",
                  "| set | pairs | keypoints median | matches old | matches new | new ∩ old / old | new ∩ old / new |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for name, r in m["agreement"].items():
            lines.append(f"| {name} | {r['pairs']} | {r['keypoints_median']:.0f} | {r['matches_old']} | "
                         f"{r['matches_new']} | {100 * r['agreement_old']:.2f} % | {100 * r['agreement_new']:.2f} % |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sets", default=",".join(SETS), help="comma-separated subset of " + ", ".join(SETS))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip-features", action="store_true")
    p.add_argument("--skip-matching", action="store_true")
    p.add_argument("--out", type=Path, default=HERE / "results")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    import cv2
    import pycolmap

    packages = ["raybundle", "numpy", "scipy", "numba", "opencv-python-headless", "pycolmap"]
    report = {"repeats": args.repeats,
              "environment": base_environment(packages, {"pycolmap": pycolmap.__version__, "cv2": cv2.__version__})}
    if not args.skip_features:
        report["features"] = bench_features(args.sets.split(","), args.repeats)
    if not args.skip_matching:
        report["matching"] = bench_matching(args.repeats)
    args.out.mkdir(parents=True, exist_ok=True)
    _, md = write_report(args.out, "features", report, markdown, dump=lambda r: json.dumps(r, indent=2, default=float))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
