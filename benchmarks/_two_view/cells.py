"""Running the cells (every method of a group on the same seeded scenes), their summaries and the targets."""

from __future__ import annotations

import math
import time

import numpy as np
from _common import OtherLoad, Targets, _ratio

from raybundle.registration.evaluate import pose_auc  # the AUC every pose benchmark reports

from .config import (
    AUC_THRESHOLDS,
    BOOTSTRAP,
    EQUAL_ACCURACY_DEG,
    LABELS,
    OPENCV_PEERS,
    PNP_METHODS,
    PNP_SUCCESS_CENTRE,
    SEED,
    SUCCESS_DEG,
    TIME_RATIO_TARGET,
)
from .methods import _run_safely, _seed_for
from .scenes import (
    _precision_recall,
    _scene_rng,
    direction_error_deg,
    make_pnp_scene,
    make_two_view_scene,
    rotation_error_deg,
)


def score(task: str, scene: dict, r: dict) -> dict:
    """Per-scene record: errors (∞ when no pose), time, inlier precision / recall."""
    rec = {"seconds": r["seconds"], "error": r["error"]}
    precision, recall = _precision_recall(r["mask"], scene["inliers"])
    rec.update(precision=precision, recall=recall,
               num_inliers=None if r["mask"] is None else int(np.count_nonzero(r["mask"])))
    if r["R"] is None:
        rec.update(rotation_deg=math.inf, translation_deg=math.inf, centre_error=math.inf, pose_deg=math.inf)
        return rec
    R, t = np.asarray(r["R"], dtype=np.float64), np.asarray(r["t"], dtype=np.float64).ravel()
    rot = rotation_error_deg(R, scene["R"])
    if task == "two_view":
        tr = direction_error_deg(t, scene["t"])
        rec.update(rotation_deg=rot, translation_deg=tr, pose_deg=max(rot, tr))
    else:
        centre = -R.T @ t
        rec.update(rotation_deg=rot, centre_error=float(np.linalg.norm(centre - scene["centre"])), pose_deg=rot)
    return rec


# ---------------------------------------------------------------------------
# Running the cells
# ---------------------------------------------------------------------------


def warm_up(fns: dict) -> dict:
    """One untimed call of every estimator on a small scene (compiles or loads raybundle's numba kernels)."""
    out = {}
    tv = make_two_view_scene(_scene_rng("warmup", 300, 0.3, 0), 300, 0.3)
    pnp = make_pnp_scene(_scene_rng("warmup", 300, 0.3, 1), 300, 0.3)
    for name, fn in fns.items():
        scene = pnp if name in PNP_METHODS else tv
        t0 = time.perf_counter()
        r = _run_safely(fn, scene, 1)
        out[name] = {"seconds": time.perf_counter() - t0, "error": r["error"]}
    return out


def run_cell(task: str, n: int, ratio: float, trials: int, groups: dict, fns: dict) -> dict:
    """Scenes 0, 1, … of one (task, N, outlier ratio) cell through every method of every group.

    groups: name -> (methods, budget seconds, minimum scenes). Every method of a group sees the same scenes (the
    first k of the cell); a group stops after a scene once its calls in this cell took ≥ budget seconds (budget > 0)
    and it has run at least the minimum, and the cell stops when every group has stopped or after ``trials``.
    """
    make = make_two_view_scene if task == "two_view" else make_pnp_scene
    names = [m for methods_, _, _ in groups.values() for m in methods_]
    runs = {name: [] for name in names}
    used = dict.fromkeys(groups, 0.0)
    active = dict.fromkeys(groups, True)
    scenes = []
    load, wall0 = OtherLoad(), time.perf_counter()
    for trial in range(trials):
        if not any(active.values()):
            break
        scene = make(_scene_rng(task, n, ratio, trial), n, ratio)
        scene_seed = int(_scene_rng(task, n, ratio, trial).integers(2**31 - 1))
        scenes.append({"trial": trial, "rotation_deg": scene.get("rotation_deg"),
                       "num_inliers": int(scene["inliers"].sum())})
        for group, (members, budget, minimum) in groups.items():
            if not active[group]:
                continue
            for name in members:
                rec = score(task, scene, _run_safely(fns[name], scene, _seed_for(scene_seed, name)))
                runs[name].append(rec)
                used[group] += rec["seconds"]
            if budget > 0 and trial + 1 >= minimum and used[group] >= budget:
                active[group] = False
    wall = time.perf_counter() - wall0
    other = load.fraction(wall)
    return {"task": task, "n": n, "outlier_ratio": ratio, "trials": trials, "scenes": scenes, "runs": runs,
            "group_scenes": {g: len(runs[m[0]]) for g, (m, _, _) in groups.items()},
            "group_seconds": used, "budgets": {g: b for g, (_, b, _) in groups.items()},
            "summary": {name: summarise(task, recs) for name, recs in runs.items()},
            "wall_seconds": wall, "other_cpu_fraction": other}


def _median(values):
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarise(task: str, recs: list[dict]) -> dict:
    n = len(recs)
    rot = np.array([r["rotation_deg"] for r in recs])
    pose = np.array([r["pose_deg"] for r in recs])
    out = {
        "scenes": n,
        "returned": sum(math.isfinite(r["rotation_deg"]) for r in recs) / n,
        "median_rotation_deg": float(np.median(rot)),
        "median_seconds": _median([r["seconds"] for r in recs]),
        "mean_seconds": _mean([r["seconds"] for r in recs]),
        "mean_precision": _mean([r["precision"] for r in recs]),
        "mean_recall": _mean([r["recall"] for r in recs]),
        "errors": sorted({r["error"] for r in recs if r["error"]}),
    }
    if task == "two_view":
        tr = np.array([r["translation_deg"] for r in recs])
        out["median_translation_deg"] = float(np.median(tr))
        out["success"] = float(np.mean(pose < SUCCESS_DEG))
        out["auc"] = pose_auc(pose, AUC_THRESHOLDS)
    else:
        ce = np.array([r["centre_error"] for r in recs])
        out["median_centre_error"] = float(np.median(ce))
        out["success"] = float(np.mean((rot < SUCCESS_DEG) & (ce < PNP_SUCCESS_CENTRE)))
        out["auc"] = pose_auc(rot, AUC_THRESHOLDS)
    return out


def auc_difference(cell: dict, a: str, b: str, threshold: float = 5.0) -> dict:
    """AUC(a) − AUC(b) and a 95% paired-bootstrap interval over the cell's scenes."""
    ea = np.array([r["pose_deg"] for r in cell["runs"][a]])
    eb = np.array([r["pose_deg"] for r in cell["runs"][b]])
    key = f"{threshold:g}"
    diff = pose_auc(ea, (threshold,))[key] - pose_auc(eb, (threshold,))[key]
    rng = np.random.default_rng([SEED, 99, cell["n"], round(1000 * cell["outlier_ratio"])])
    boot = []
    for _ in range(BOOTSTRAP):
        idx = rng.integers(len(ea), size=len(ea))
        boot.append(pose_auc(ea[idx], (threshold,))[key] - pose_auc(eb[idx], (threshold,))[key])
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"difference": diff, "ci95": [float(lo), float(hi)]}


# ---------------------------------------------------------------------------
# Targets
# ---------------------------------------------------------------------------


def time_ratios(cells: list[dict]) -> list[dict]:
    rows = []
    for c in cells:
        s = c["summary"]
        for ours, peers in OPENCV_PEERS.items():
            peers = [p for p in peers if p in s]
            if ours not in s or not peers:
                continue
            rows.append({
                "task": c["task"], "n": c["n"], "outlier_ratio": c["outlier_ratio"], "method": ours,
                "scenes": s[ours]["scenes"],
                "median": {p: _ratio(s[ours]["median_seconds"], s[p]["median_seconds"]) for p in peers},
                "mean": {p: _ratio(s[ours]["mean_seconds"], s[p]["mean_seconds"]) for p in peers},
            })
    return rows


def targets(cells: list[dict]) -> list[dict]:
    out = Targets()
    add = out.add
    ess = [c for c in cells if "raybundle-E" in c["summary"]]
    if ess:
        auc_ok, time_ok, auc_parts, time_parts = True, True, [], []
        for c in ess:
            a, b = c["summary"]["raybundle-E"], c["summary"]["opencv-E"]
            d = c["auc_difference_E"]
            ok = a["auc"]["5"] >= b["auc"]["5"]
            auc_ok &= ok
            ok_mark = " ✓" if ok else " ✗"
            auc_parts.append(f"N={c['n']} {100 * c['outlier_ratio']:.0f}%: {a['auc']['5']:.3f} vs {b['auc']['5']:.3f}"
                             f" (Δ {d['difference']:+.3f}, 95% CI {d['ci95'][0]:+.3f}…{d['ci95'][1]:+.3f})"
                             f"{ok_mark}")
            r = _ratio(a["median_seconds"], b["median_seconds"])
            ok = r is not None and r <= TIME_RATIO_TARGET
            time_ok &= ok
            time_parts.append(f"N={c['n']} {100 * c['outlier_ratio']:.0f}%: {1e3 * a['median_seconds']:.1f} / "
                              f"{1e3 * b['median_seconds']:.1f} ms = {r:.2f}×{' ✓' if ok else ' ✗'}")
        add("Essential matrix: raybundle AUC@5° ≥ OpenCV's at every outlier ratio (and N)", auc_ok,
            "; ".join(auc_parts))
        add(f"Essential matrix: raybundle median time ≤ {TIME_RATIO_TARGET}× OpenCV's (findEssentialMat + "
            "recoverPose) at every outlier ratio (and N)", time_ok, "; ".join(time_parts))
    pnp = [c for c in cells if "raybundle-PnP" in c["summary"]]
    for peer in ("opencv-PnP-P3P", "opencv-PnP-ITERATIVE"):
        if not pnp:
            break
        ok_all, parts = True, []
        for c in pnp:
            a, b = c["summary"]["raybundle-PnP"], c["summary"][peer]
            r = _ratio(a["median_seconds"], b["median_seconds"])
            acc = a["median_rotation_deg"] <= b["median_rotation_deg"] + EQUAL_ACCURACY_DEG
            fast = r is not None and r <= TIME_RATIO_TARGET
            ok_all &= fast and acc
            parts.append(f"{100 * c['outlier_ratio']:.0f}%: time {1e3 * a['median_seconds']:.2f} / "
                         f"{1e3 * b['median_seconds']:.2f} ms = {r:.2f}× {'✓' if fast else '✗'}, median rotation "
                         f"error {a['median_rotation_deg']:.3f}° vs {b['median_rotation_deg']:.3f}° "
                         f"{'(equal or better ✓)' if acc else '(worse ✗)'}")
        add(f"PnP RANSAC: raybundle median time ≤ {TIME_RATIO_TARGET}× {LABELS[peer]}'s at equal accuracy "
            f"(median rotation error ≤ OpenCV's + {EQUAL_ACCURACY_DEG}°) at every outlier ratio", ok_all,
            "; ".join(parts))
    return out

