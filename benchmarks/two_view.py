"""Robust two-view geometry and absolute pose, side by side: raybundle vs OpenCV on seeded synthetic scenes.

Run ``python benchmarks/two_view.py`` (``--quick`` for a few scenes while developing, ``--help`` for the rest). It
writes ``two_view.md`` (tables and targets), ``two_view.json`` (configuration, environment, every scene's numbers)
and ``two_view_auc.png`` (essential-matrix AUC@5° vs outlier ratio) into ``--out`` (default benchmarks/results).

Scenes are generated once per (task, N, outlier ratio, trial) from fixed seeds, and within a cell every method of a
group (essential matrix, fundamental matrix, PnP) runs on exactly the same scenes; per-group time budgets (see
``--help``) can stop a slow group after fewer scenes than ``--trials``, and the report gives each count:

- **Two-view** (essential and fundamental matrix): PINHOLE camera f = 800, 640×480, principal point at the centre;
  camera 2's centre at distance 1 (the baseline) in a uniformly random direction from camera 1, looking at a random
  point about 5–9 units in front of camera 1 and rolled about its axis by up to ±25° (relative rotations of up to
  about 33°); N points with camera-1 depth 4–10, in front of both cameras and inside both images; Gaussian noise of
  σ = 1 px on every coordinate of both images; a fraction of the correspondences replaced by outliers whose image-2
  point is uniform over image 2.
- **Absolute pose** (PnP): the same camera, N = 1000 points at camera depth 4–10 inside the image, exact 3D points, σ
  = 1 px noise on the 2D points, a uniformly random cam_from_world rotation and a camera centre in [−5, 5]³;
  outliers have a uniform random 2D point.

All methods run in this one process, one scene at a time, each method in turn on the same scene; each call is timed
with ``time.perf_counter`` around the estimator alone (the pose recovery included where it is part of the method,
see the report). Every estimator is called once, untimed, before the timed runs so that numba's kernels are
compiled or loaded from cache. OpenCV runs with ``cv2.setNumThreads(2)``, numba with 2 threads, the BLAS pools with
2 threads.
"""

from __future__ import annotations

import os

THREADS = 2
THREAD_ENV = {name: str(THREADS) for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}
for _name, _value in THREAD_ENV.items():  # before numpy / numba / cv2 create their thread pools
    os.environ.setdefault(_name, _value)

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # _common

from _common import (  # noqa: E402  (needs the path above)
    _atomic_write_text,
    _git,
    _pct,
    _ratio,
    _version,
    base_environment,
    save_figure,
)

from raybundle.geometry.rotation import random_rotation  # noqa: E402
from raybundle.registration.evaluate import pose_auc  # noqa: E402  (the AUC every pose benchmark reports)
from raybundle.synthetic import two_view as synthetic_two_view  # noqa: E402
from raybundle.synthetic.two_view import look_at  # noqa: E402

# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------

SEED = 20240611
FOCAL = 800.0
WIDTH, HEIGHT = 640, 480
BASELINE = 1.0
DEPTH_RANGE = (4.0, 10.0)
MAX_ROLL_DEG = 25.0
NOISE_PX = 1.0
IMAGE_MARGIN_PX = 2.0  # noise-free projections lie at least this far inside the image
PNP_CENTRE_BOX = 5.0

SIZES = (1000, 5000)
OUTLIER_RATIOS = (0.1, 0.3, 0.5, 0.7)
PNP_SIZE = 1000
TRIALS = 20
QUICK_TRIALS = 2
LARGE_RATIOS = (0.3,)  # outlier ratios at which the largest N runs (time budget)
# Per-cell time budgets (seconds of the group's own calls): after a scene, a group of methods stops drawing
# scenes once its calls in this cell have taken this long and it has run MIN_TRIALS scenes. 0 = no budget.
E_BUDGET_S = 100.0
F_BUDGET_S = 25.0
PNP_BUDGET_S = 25.0
MIN_TRIALS = 5

# Method settings, the same on both sides where both have them.
EPIPOLAR_THRESHOLD_PX = 1.0  # findEssentialMat/findFundamentalMat threshold; raybundle's max_error
PNP_THRESHOLD_PX = 4.0  # solvePnPRansac reprojectionError; raybundle's max_error
CONFIDENCE = 0.999
MAX_ITERATIONS = 10000  # OpenCV maxIters / iterationsCount and raybundle's RANSAC cap

# Metrics.
AUC_THRESHOLDS = (5.0, 10.0)
SUCCESS_DEG = 5.0
PNP_SUCCESS_CENTRE = 0.5  # scene units (depths are 4–10)
EQUAL_ACCURACY_DEG = 0.1
TIME_RATIO_TARGET = 1.5
BOOTSTRAP = 2000
OTHER_LOAD_WARN = 0.10

TWO_VIEW_E = ("raybundle-E", "opencv-E", "opencv-E-MAGSAC")
TWO_VIEW_F = ("raybundle-F", "opencv-F-RANSAC", "opencv-F-MAGSAC")
PNP_METHODS = ("raybundle-PnP", "opencv-PnP-P3P", "opencv-PnP-ITERATIVE")
LABELS = {
    "raybundle-E": "raybundle estimate_essential",
    "opencv-E": "cv2.findEssentialMat (RANSAC) + recoverPose",
    "opencv-E-MAGSAC": "cv2.findEssentialMat (USAC_MAGSAC) + recoverPose [reference]",
    "raybundle-F": "raybundle estimate_fundamental",
    "opencv-F-RANSAC": "cv2.findFundamentalMat FM_RANSAC",
    "opencv-F-MAGSAC": "cv2.findFundamentalMat USAC_MAGSAC",
    "raybundle-PnP": "raybundle estimate_absolute_pose",
    "opencv-PnP-P3P": "cv2.solvePnPRansac SOLVEPNP_P3P",
    "opencv-PnP-ITERATIVE": "cv2.solvePnPRansac SOLVEPNP_ITERATIVE (default)",
}
OPENCV_PEERS = {
    "raybundle-E": ("opencv-E", "opencv-E-MAGSAC"),
    "raybundle-F": ("opencv-F-RANSAC", "opencv-F-MAGSAC"),
    "raybundle-PnP": ("opencv-PnP-P3P", "opencv-PnP-ITERATIVE"),
}


# ---------------------------------------------------------------------------
# Small helpers (the house style of bundle_adjustment.py)
# ---------------------------------------------------------------------------


def _clean(obj):
    """JSON-safe copy: numpy scalars and arrays to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


_NUMBER_LIST = re.compile(r"\[\s*\n\s*((?:[-+0-9.eEnul]+,\s*\n\s*)*[-+0-9.eEnul]+)\s*\n\s*\]")


def _dump_json(report: dict) -> str:
    """The report as indented JSON with lists of numbers on one line."""
    text = json.dumps(_clean(report), indent=1)
    return _NUMBER_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text) + "\n"


def _cpu_busy_seconds() -> float | None:
    """CPU seconds (all cores) spent busy since boot, from /proc/stat."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
        ticks = [int(v) for v in fields]
        idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)
        return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    return None


def _own_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def environment() -> dict:
    env = base_environment(["raybundle", "numpy", "scipy", "numba"],
                           {"opencv": cv2.__version__, "opencv_dist": _version("opencv-python-headless")})
    env.update({
        "git_status_geometry": _git("status", "--porcelain", "--", "src/raybundle/geometry"),
        "threads": {"cv2.getNumThreads()": cv2.getNumThreads(), "numba.get_num_threads()": numba.get_num_threads(),
                    "numba.config.NUMBA_NUM_THREADS": numba.config.NUMBA_NUM_THREADS},
        "thread_env": {k: os.environ.get(k) for k in THREAD_ENV},
    })
    return env


# ---------------------------------------------------------------------------
# Geometry helpers and metrics
# ---------------------------------------------------------------------------


def intrinsics() -> np.ndarray:
    return np.array([[FOCAL, 0.0, WIDTH / 2.0], [0.0, FOCAL, HEIGHT / 2.0], [0.0, 0.0, 1.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def rotation_error_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Angle of R_estᵀ·R_gt in degrees."""
    c = (np.trace(R_est.T @ R_gt) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def direction_error_deg(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Angle between two translation directions in degrees (signed: a reversed t is 180°)."""
    n = np.linalg.norm(t_est) * np.linalg.norm(t_gt)
    if not n > 0.0 or not np.isfinite(n):
        return math.inf
    c = float(t_est @ t_gt) / n
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _precision_recall(mask, gt_inliers: np.ndarray) -> tuple[float | None, float | None]:
    if mask is None:
        return None, None
    mask = np.asarray(mask, dtype=bool).ravel()
    if mask.shape != gt_inliers.shape:
        return None, None
    tp = int(np.count_nonzero(mask & gt_inliers))
    found = int(np.count_nonzero(mask))
    precision = tp / found if found else None
    recall = tp / int(np.count_nonzero(gt_inliers)) if gt_inliers.any() else None
    return precision, recall


# ---------------------------------------------------------------------------
# Seeded synthetic scenes
# ---------------------------------------------------------------------------


def _scene_rng(task: str, n: int, ratio: float, trial: int) -> np.random.Generator:
    task_id = {"two_view": 1, "pnp": 2, "warmup": 3}[task]
    return np.random.default_rng([SEED, task_id, n, round(1000 * ratio), trial])


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def _points_in_view(rng: np.random.Generator, K: np.ndarray, count: int) -> np.ndarray:
    """count points (camera frame) whose projection is uniform over the image (within the margin), depth 4–10."""
    m = IMAGE_MARGIN_PX
    u = rng.uniform([m, m], [WIDTH - m, HEIGHT - m], size=(count, 2))
    depth = rng.uniform(*DEPTH_RANGE, size=count)
    rays = np.column_stack([u, np.ones(count)]) @ np.linalg.inv(K).T
    return rays * depth[:, None]


def _outliers(rng: np.random.Generator, n: int, ratio: float) -> np.ndarray:
    """Boolean mask (n,) of round(ratio·n) outliers at random positions."""
    mask = np.zeros(n, dtype=bool)
    mask[rng.choice(n, size=round(ratio * n), replace=False)] = True
    return mask


def make_two_view_scene(rng: np.random.Generator, n: int, ratio: float) -> dict:
    """A relative pose cam2_from_cam1 (x2 = R·x1 + t, ‖t‖ = baseline) and n noisy correspondences with outliers, drawn
    by ``raybundle.synthetic.two_view`` with camera 2 aimed at a random point in front of camera 1."""
    K = intrinsics()
    centre2 = BASELINE * _unit(rng.normal(size=3))
    target = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-0.75, 0.75), rng.uniform(5.0, 9.0)])
    R = look_at(centre2, target, math.radians(rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG)))
    t = -R @ centre2
    scene = synthetic_two_view.make_two_view_scene(
        rng, n, K1=K, K2=K, noise=NOISE_PX, image_size=(WIDTH, HEIGHT), pose=(R, t), in_image2=True,
        margin=IMAGE_MARGIN_PX, outlier_ratio=ratio)
    return {"K": K, "x1": scene.x1, "x2": scene.x2, "R": R, "t": t, "inliers": scene.inlier,
            "rotation_deg": rotation_error_deg(R, np.eye(3))}


def make_pnp_scene(rng: np.random.Generator, n: int, ratio: float) -> dict:
    """cam_from_world (x_cam = R·x_world + t) and n 3D–2D correspondences (exact 3D, noisy 2D) with outliers."""
    K = intrinsics()
    X_cam = _points_in_view(rng, K, n)
    R = random_rotation(rng)
    centre = rng.uniform(-PNP_CENTRE_BOX, PNP_CENTRE_BOX, size=3)
    t = -R @ centre
    X_world = (X_cam - t) @ R  # Rᵀ·(x_cam − t)
    x = _project(K, X_cam) + rng.normal(scale=NOISE_PX, size=(n, 2))
    out = _outliers(rng, n, ratio)
    x[out] = rng.uniform([0.0, 0.0], [WIDTH, HEIGHT], size=(int(out.sum()), 2))
    return {"K": K, "X": X_world, "x": x, "R": R, "t": t, "centre": centre, "inliers": ~out}


# ---------------------------------------------------------------------------
# Methods: each returns {"R", "t", "mask", "seconds", "error"} (R, t None when no pose came back)
# ---------------------------------------------------------------------------


def _none(seconds: float, error: str | None = None) -> dict:
    return {"R": None, "t": None, "mask": None, "seconds": seconds, "error": error}


def _first_3x3(M) -> np.ndarray | None:
    """findEssentialMat/findFundamentalMat may stack several solutions (3k, 3); the first one, or None."""
    if M is None:
        return None
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 2 or M.shape[1] != 3 or M.shape[0] < 3 or M.shape[0] % 3:
        return None
    M = M[:3]
    return M if np.all(np.isfinite(M)) and np.linalg.norm(M) > 0 else None


def _recover_pose(E: np.ndarray, x1: np.ndarray, x2: np.ndarray, K: np.ndarray, mask) -> tuple:
    """cv2.recoverPose on E with the given inlier mask: (R, t (3,), cheirality mask) or (None, None, None)."""
    m = None if mask is None else np.asarray(mask, dtype=np.uint8).reshape(-1, 1).copy()
    count, R, t, m = cv2.recoverPose(E, x1, x2, K, mask=m)
    if count <= 0:
        return None, None, None
    return R, t.ravel(), m.ravel().astype(bool)


def _seed_for(scene_seed: int, method: str) -> int:
    return (scene_seed * 1_000_003 + sum(map(ord, method))) % (2**31 - 1)


class Raybundle:
    """raybundle's estimators and options, looked up when the benchmark starts (the modules are new)."""

    def __init__(self) -> None:
        import importlib

        from raybundle import Camera

        self.modules, self.import_errors = {}, {}
        for name in ("two_view", "absolute_pose"):
            try:
                self.modules[name] = importlib.import_module(f"raybundle.geometry.{name}")
            except Exception as exc:  # reported, and the methods that need it fail on every scene
                self.import_errors[name] = f"{type(exc).__name__}: {exc}"
        self.camera = Camera("PINHOLE", [FOCAL, FOCAL, WIDTH / 2.0, HEIGHT / 2.0], WIDTH, HEIGHT)
        self.options_used = {}

    @property
    def two_view(self):
        return self.modules.get("two_view") or self._missing("two_view")

    @property
    def absolute_pose(self):
        return self.modules.get("absolute_pose") or self._missing("absolute_pose")

    def _missing(self, name: str):
        raise ImportError(f"raybundle.geometry.{name} did not import: {self.import_errors.get(name)}")

    # Options: set the fields both sides share (threshold, confidence, iteration cap, seed) where raybundle's
    # options class has them; everything else stays at raybundle's defaults. The fields used are reported.
    def _options(self, cls, threshold: float, seed: int):
        fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set(
            inspect.signature(cls).parameters)
        kwargs = {}
        ransac_fields = {}
        for name in ("max_error", "threshold", "max_error_px", "ransac_threshold"):
            if name in fields:
                kwargs[name] = threshold
                break
        for name, value in (("confidence", CONFIDENCE), ("max_iterations", MAX_ITERATIONS), ("seed", seed)):
            if name in fields:
                kwargs[name] = value
        if "ransac" in fields and not {"max_error", "threshold"} & kwargs.keys():
            from raybundle.robust.ransac import RansacOptions

            ransac_fields = {"max_error": threshold, "confidence": CONFIDENCE, "max_iterations": MAX_ITERATIONS,
                             "seed": seed}
            kwargs["ransac"] = RansacOptions(**ransac_fields)
        options = cls(**kwargs)
        used = {k: ("per call, from the scene seed" if k == "seed" else v) for k, v in kwargs.items() if k != "ransac"}
        if ransac_fields:
            used["ransac"] = {k: ("per call" if k == "seed" else v) for k, v in ransac_fields.items()}
        self.options_used[cls.__name__] = used
        return options

    def essential(self, scene: dict, seed: int) -> dict:
        options = self._options(self.two_view.TwoViewOptions, EPIPOLAR_THRESHOLD_PX, seed)
        t0 = time.perf_counter()
        res = self.two_view.estimate_essential(scene["x1"], scene["x2"], self.camera, self.camera, options=options)
        seconds = time.perf_counter() - t0
        pose = getattr(res, "cam2_from_cam1", None)
        if pose is None or res.E is None:
            return _none(seconds, "no pose")
        return {"R": np.asarray(pose.rotation), "t": np.asarray(pose.translation), "mask": res.inlier_mask,
                "seconds": seconds, "error": None}

    def fundamental(self, scene: dict, seed: int) -> dict:
        options = self._options(self.two_view.TwoViewOptions, EPIPOLAR_THRESHOLD_PX, seed)
        t0 = time.perf_counter()
        res = self.two_view.estimate_fundamental(scene["x1"], scene["x2"], options=options)
        seconds = time.perf_counter() - t0
        return _fundamental_pose(getattr(res, "F", None), res.inlier_mask, scene, seconds)

    def pnp(self, scene: dict, seed: int) -> dict:
        options = self._options(self.absolute_pose.AbsolutePoseOptions, PNP_THRESHOLD_PX, seed)
        t0 = time.perf_counter()
        res = self.absolute_pose.estimate_absolute_pose(scene["X"], scene["x"], self.camera, options=options)
        seconds = time.perf_counter() - t0
        pose = getattr(res, "cam_from_world", None)
        if pose is None or not getattr(res, "success", True):
            return _none(seconds, "no pose")
        return {"R": np.asarray(pose.rotation), "t": np.asarray(pose.translation), "mask": res.inlier_mask,
                "seconds": seconds, "error": None}


def _fundamental_pose(F, mask, scene: dict, seconds: float) -> dict:
    """The pose of F the same way for every method (untimed): E = Kᵀ·F·K, cv2.recoverPose with F's inlier mask."""
    F = _first_3x3(F)
    if F is None:
        return _none(seconds, "no F")
    K = scene["K"]
    R, t, _ = _recover_pose(K.T @ F @ K, scene["x1"], scene["x2"], K, mask)
    if R is None:
        return {"R": None, "t": None, "mask": mask, "seconds": seconds, "error": "no point in front"}
    return {"R": R, "t": t, "mask": mask, "seconds": seconds, "error": None}


def _opencv_essential(method: int):
    def run(scene: dict, seed: int) -> dict:
        K, x1, x2 = scene["K"], scene["x1"], scene["x2"]
        cv2.setRNGSeed(seed)
        t0 = time.perf_counter()
        E, mask = cv2.findEssentialMat(x1, x2, K, method=method, prob=CONFIDENCE, threshold=EPIPOLAR_THRESHOLD_PX,
                                       maxIters=MAX_ITERATIONS)
        E = _first_3x3(E)
        R = t = None
        if E is not None:
            R, t, _ = _recover_pose(E, x1, x2, K, mask)
        seconds = time.perf_counter() - t0
        mask = None if mask is None else mask.ravel().astype(bool)
        if R is None:
            return {"R": None, "t": None, "mask": mask, "seconds": seconds, "error": "no pose"}
        return {"R": R, "t": t, "mask": mask, "seconds": seconds, "error": None}

    return run


def _opencv_fundamental(method: int):
    def run(scene: dict, seed: int) -> dict:
        cv2.setRNGSeed(seed)
        t0 = time.perf_counter()
        F, mask = cv2.findFundamentalMat(scene["x1"], scene["x2"], method, EPIPOLAR_THRESHOLD_PX, CONFIDENCE,
                                         MAX_ITERATIONS)
        seconds = time.perf_counter() - t0
        return _fundamental_pose(F, None if mask is None else mask.ravel().astype(bool), scene, seconds)

    return run


def _opencv_pnp(flags: int):
    def run(scene: dict, seed: int) -> dict:
        cv2.setRNGSeed(seed)
        t0 = time.perf_counter()
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            scene["X"], scene["x"], scene["K"], None, iterationsCount=MAX_ITERATIONS,
            reprojectionError=PNP_THRESHOLD_PX, confidence=CONFIDENCE, flags=flags)
        seconds = time.perf_counter() - t0
        mask = np.zeros(len(scene["x"]), dtype=bool)
        if inliers is not None:
            mask[np.asarray(inliers).ravel()] = True
        if not ok or rvec is None:
            return {"R": None, "t": None, "mask": mask, "seconds": seconds, "error": "no pose"}
        return {"R": cv2.Rodrigues(rvec)[0], "t": tvec.ravel(), "mask": mask, "seconds": seconds, "error": None}

    return run


def methods(rb: Raybundle) -> dict:
    return {
        "raybundle-E": rb.essential,
        "opencv-E": _opencv_essential(cv2.RANSAC),
        "opencv-E-MAGSAC": _opencv_essential(cv2.USAC_MAGSAC),
        "raybundle-F": rb.fundamental,
        "opencv-F-RANSAC": _opencv_fundamental(cv2.FM_RANSAC),
        "opencv-F-MAGSAC": _opencv_fundamental(cv2.USAC_MAGSAC),
        "raybundle-PnP": rb.pnp,
        "opencv-PnP-P3P": _opencv_pnp(cv2.SOLVEPNP_P3P),
        "opencv-PnP-ITERATIVE": _opencv_pnp(cv2.SOLVEPNP_ITERATIVE),
    }


def _run_safely(fn, scene: dict, seed: int) -> dict:
    t0 = time.perf_counter()
    try:
        return fn(scene, seed)
    except Exception as exc:  # a method that raises has failed on this scene; the message goes to the report
        return _none(time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")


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
    busy0, own0, wall0 = _cpu_busy_seconds(), _own_cpu_seconds(), time.perf_counter()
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
    busy1, own1 = _cpu_busy_seconds(), _own_cpu_seconds()
    other = None
    if busy0 is not None and busy1 is not None and wall > 0:
        other = max(0.0, (busy1 - busy0) - (own1 - own0)) / (wall * (os.cpu_count() or 1))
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
    out = []

    def add(name, met, detail):
        out.append({"target": name, "status": "met" if met else "not met", "detail": detail})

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


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


def _f(x, spec: str = ".3f", none: str = "—") -> str:
    return none if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _ms(x) -> str:
    return "—" if x is None else (f"{1e3 * x:.2f}" if x < 0.1 else f"{1e3 * x:.1f}")


def _rat(x) -> str:
    return "—" if x is None else f"{x:.2f}×"


def _md(text: str, limit: int = 2000) -> str:
    text = " ".join(str(text).split()).replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 1] + "…"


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
                f"{_f(s['auc']['5'])} | {_f(s['auc']['10'])} | {_f(s['median_rotation_deg'])} | "
                f"{_f(second, '.3f' if task == 'two_view' else '.4f')} | {_ms(s['median_seconds'])} | "
                f"{_ms(s['mean_seconds'])} | {_f(s['mean_precision'])} | {_f(s['mean_recall'])} | "
                f"{_md(fails, 120) if fails else ''} |")
    return lines


def render_markdown(report: dict) -> str:
    env, cfg = report["environment"], report["config"]
    v = env["versions"]
    cells = report["cells"]
    pending = env.get("git_status_geometry")
    geometry_status = f"; uncommitted in src/raybundle/geometry: `{_md(pending, 300)}`" if pending else ""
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
    warm_text = ", ".join(f"{k} {x['seconds']:.2f} s" for k, x in report["warmup"].items())
    lines = [
        "# Robust two-view geometry and absolute pose: raybundle vs OpenCV",
        "",
        f"- **Date**: {env['date']}",
        f"- **Machine**: {env['cpu']}, {env['logical_cores']} logical cores, {_f(env['memory_gib'], '.0f')} GiB RAM, "
        f"{env['os']}; load average at start {', '.join(f'{x:.2f}' for x in env['load_average'] or [])}",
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
        f"±{MAX_ROLL_DEG:g}° (relative rotation {_f(cfg.get('rotation_deg_range', [None])[0], '.1f')}–"
        f"{_f(cfg.get('rotation_deg_range', [None, None])[1], '.1f')}° over the scenes); points at camera-1 depth "
        f"{DEPTH_RANGE[0]:g}–{DEPTH_RANGE[1]:g}, in front of both cameras and inside both images; Gaussian noise "
        f"σ = {NOISE_PX:g} px on both images; outliers = correspondences whose image-2 point is replaced by a uniform "
        f"random pixel. PnP: {PNP_SIZE} points at camera depth {DEPTH_RANGE[0]:g}–{DEPTH_RANGE[1]:g} inside the image, "
        f"exact 3D, σ = {NOISE_PX:g} px on the 2D points, random rotation, camera centre in "
        f"[−{PNP_CENTRE_BOX:g}, {PNP_CENTRE_BOX:g}]³; outliers = uniform random 2D points.",
        f"- **Settings (both sides)**: epipolar threshold {EPIPOLAR_THRESHOLD_PX:g} px, PnP reprojection threshold "
        f"{PNP_THRESHOLD_PX:g} px, confidence {CONFIDENCE}, at most {MAX_ITERATIONS} RANSAC iterations (OpenCV "
        "`maxIters` / `iterationsCount`; OpenCV's own default for findEssentialMat/findFundamentalMat is 1000). "
        f"raybundle options set: {_md(json.dumps(_clean(report.get('raybundle_options', {}))), 600)}; every other "
        "raybundle option at its default. OpenCV RNG seeded per call with `cv2.setRNGSeed`; raybundle seeded per call.",
        f"- **Scene counts**: {budget_text}",
        "- **What is timed**: raybundle `estimate_essential` (RANSAC + its own pose/cheirality) vs "
        "`cv2.findEssentialMat` + `cv2.recoverPose` (with findEssentialMat's mask); raybundle `estimate_fundamental` "
        "vs `cv2.findFundamentalMat` alone — the pose of every F is then recovered *untimed and the same way*: E = "
        "Kᵀ·F·K, `cv2.recoverPose` with that method's inlier mask; raybundle `estimate_absolute_pose` vs "
        "`cv2.solvePnPRansac` (distortion None). Wall time with `time.perf_counter`, after one untimed warm-up call "
        f"of every method ({_md(warm_text, 600)}).",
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
                         f"| {LABELS[peer]} | {_rat(r)} | {_rat(row['mean'][peer])} |")
    lines += ["", "## Targets", "", "| target | status | numbers |", "|---|---|---|"]
    for t in report["targets"]:
        status = {"met": "**met**", "not met": "**not met**"}.get(t["status"], t["status"])
        lines.append(f"| {t['target']} | {status} | {_md(t['detail'])} |")
    lines += ["", "## Notes", ""]
    notes = list(report.get("notes", []))
    ref = [c for c in cells if {"raybundle-E", "opencv-E-MAGSAC"} <= c["summary"].keys()]
    if ref:
        notes.append("Reference, not a target: OpenCV's USAC_MAGSAC essential matrix vs raybundle, AUC@5° "
                     + "; ".join(f"N={c['n']} {100 * c['outlier_ratio']:.0f}%: "
                                 f"{_f(c['summary']['opencv-E-MAGSAC']['auc']['5'])} vs "
                                 f"{_f(c['summary']['raybundle-E']['auc']['5'])}" for c in ref) + ".")
    for c in cells:
        if c["other_cpu_fraction"] is not None and c["other_cpu_fraction"] > OTHER_LOAD_WARN:
            notes.append(f"{c['task']} N={c['n']} {100 * c['outlier_ratio']:.0f}%: other processes used "
                         f"{100 * c['other_cpu_fraction']:.0f}% of the CPUs while this cell ran; its timings are "
                         "disturbed.")
    lines += [f"- {_md(n, 600)}" for n in notes] or ["- None."]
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


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _floats_or_all(text: str) -> tuple[float, ...] | str:
    return "all" if text.strip() == "all" else _floats(text)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x.strip())


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_TRIALS} scenes per cell, N = {SIZES[0]} only, no time budgets (for development)")
    p.add_argument("--trials", type=int,
                   help=f"scenes per cell at most (default {TRIALS}; {QUICK_TRIALS} with --quick)")
    p.add_argument("--sizes", type=_ints,
                   help=f"two-view N values, comma-separated (default {','.join(map(str, SIZES))})")
    p.add_argument("--ratios", type=_floats,
                   help=f"outlier ratios, comma-separated (default {','.join(map(str, OUTLIER_RATIOS))})")
    p.add_argument("--large-ratios", type=_floats_or_all,
                   help="outlier ratios at which the largest of several N runs (default "
                        f"{','.join(map(str, LARGE_RATIOS))}; 'all' is --ratios)")
    p.add_argument("--e-budget", type=float, default=E_BUDGET_S,
                   help=f"seconds per cell for the essential-matrix methods' calls (default {E_BUDGET_S:g}; 0: none)")
    p.add_argument("--f-budget", type=float, default=F_BUDGET_S,
                   help=f"seconds per cell for the fundamental-matrix methods' calls (default {F_BUDGET_S:g})")
    p.add_argument("--pnp-budget", type=float, default=PNP_BUDGET_S,
                   help=f"seconds per cell for the PnP methods' calls (default {PNP_BUDGET_S:g})")
    p.add_argument("--min-trials", type=int, default=MIN_TRIALS,
                   help=f"scenes per cell and group before a budget can stop it (default {MIN_TRIALS})")
    p.add_argument("--no-budget", action="store_true", help="run every cell to --trials scenes")
    p.add_argument("--no-pnp", action="store_true", help="skip the absolute-pose benchmark")
    p.add_argument("--no-fundamental", action="store_true", help="skip the fundamental-matrix methods")
    args = p.parse_args(argv)
    args.trials = args.trials or (QUICK_TRIALS if args.quick else TRIALS)
    if args.trials < 1 or args.min_trials < 1:
        p.error("--trials and --min-trials must be >= 1")
    args.sizes = args.sizes or ((SIZES[0],) if args.quick else SIZES)
    args.ratios = args.ratios or OUTLIER_RATIOS
    if any(not 0.0 <= r < 1.0 for r in args.ratios):
        p.error("outlier ratios must lie in [0, 1)")
    args.large_ratios = args.ratios if args.large_ratios == "all" else (args.large_ratios or LARGE_RATIOS)
    if args.quick or args.no_budget:
        args.e_budget = args.f_budget = args.pnp_budget = 0.0
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    cv2.setNumThreads(THREADS)
    numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))
    out_dir: Path = args.out
    out_dir.mkdir(parents=True, exist_ok=True)
    env = environment()
    t_start = time.perf_counter()
    print(f"two-view benchmark: N {args.sizes}, outlier ratios {args.ratios}, up to {args.trials} scenes per cell; "
          f"{env['cpu']}, {env['logical_cores']} cores, cv2 threads {cv2.getNumThreads()}, numba threads "
          f"{numba.get_num_threads()}", flush=True)
    rb = Raybundle()
    fns = methods(rb)
    two_view_groups = {"E": (TWO_VIEW_E, args.e_budget, args.min_trials)}
    if not args.no_fundamental:
        two_view_groups["F"] = (TWO_VIEW_F, args.f_budget, args.min_trials)
    pnp_groups = {"PnP": (PNP_METHODS, args.pnp_budget, args.min_trials)}
    active = [m for g in (two_view_groups, {} if args.no_pnp else pnp_groups) for ms, _, _ in g.values() for m in ms]
    warm = warm_up({k: fns[k] for k in active})
    print("[warm-up] " + ", ".join(f"{k} {v['seconds']:.2f} s" + (f" ({v['error']})" if v["error"] else "")
                                   for k, v in warm.items()), flush=True)

    plan = []
    largest = max(args.sizes)
    for n in args.sizes:
        big = n == largest and len(args.sizes) > 1
        for ratio in args.ratios:
            if not big or ratio in args.large_ratios:
                plan.append(("two_view", n, ratio, two_view_groups))
    if not args.no_pnp:
        plan += [("pnp", PNP_SIZE, ratio, pnp_groups) for ratio in args.ratios]

    cells = []
    for i, (task, n, ratio, groups) in enumerate(plan, 1):
        try:
            cell = run_cell(task, n, ratio, args.trials, groups, fns)
        except Exception:
            traceback.print_exc()
            return 1
        if task == "two_view":
            cell["auc_difference_E"] = auc_difference(cell, "raybundle-E", "opencv-E")
        cells.append(cell)
        s = cell["summary"]
        parts = [f"{name} AUC@5 {_f(s[name]['auc']['5'], '.3f')} med {_ms(s[name]['median_seconds'])} ms"
                 for name in s]
        scenes = ", ".join(f"{g} {k}" for g, k in cell["group_scenes"].items())
        print(f"[{i}/{len(plan)}] {task} N={n} outliers {100 * ratio:.0f}% (scenes: {scenes}; "
              f"{cell['wall_seconds']:.1f} s): " + "; ".join(parts), flush=True)

    rot = [sc["rotation_deg"] for c in cells if c["task"] == "two_view" for sc in c["scenes"]]
    report = {
        "environment": env,
        "config": {"quick": args.quick, "trials": args.trials, "sizes": args.sizes, "ratios": args.ratios,
                   "large_ratios": args.large_ratios, "pnp_size": PNP_SIZE,
                   "budgets_seconds": {"E": args.e_budget, "F": args.f_budget, "PnP": args.pnp_budget},
                   "min_trials": args.min_trials,
                   "seed": SEED, "focal": FOCAL, "image": [WIDTH, HEIGHT], "baseline": BASELINE,
                   "depth_range": DEPTH_RANGE, "max_roll_deg": MAX_ROLL_DEG, "noise_px": NOISE_PX,
                   "epipolar_threshold_px": EPIPOLAR_THRESHOLD_PX, "pnp_threshold_px": PNP_THRESHOLD_PX,
                   "confidence": CONFIDENCE, "max_iterations": MAX_ITERATIONS, "success_deg": SUCCESS_DEG,
                   "pnp_success_centre": PNP_SUCCESS_CENTRE, "auc_thresholds": AUC_THRESHOLDS,
                   "rotation_deg_range": [min(rot), max(rot)] if rot else None},
        "raybundle_options": rb.options_used,
        "raybundle_import_errors": rb.import_errors,
        "warmup": warm,
        "cells": cells,
    }
    report["time_ratios"] = time_ratios(cells)
    report["targets"] = targets(cells)
    notes = []
    if len(args.sizes) > 1 and set(args.large_ratios) != set(args.ratios):
        notes.append(f"N = {largest} ran only at outlier ratio(s) "
                     f"{', '.join(f'{100 * r:.0f}%' for r in args.large_ratios)} (time budget).")
    notes.append("One scene moves an AUC by up to 1/(scenes in the cell); the essential-matrix target row gives a "
                 "95% paired-bootstrap interval for each AUC@5° difference.")
    notes += [f"raybundle.geometry.{k} failed to import: {v}" for k, v in rb.import_errors.items()]
    report["notes"] = notes
    report["config"]["total_seconds"] = time.perf_counter() - t_start

    md = render_markdown(report)
    _atomic_write_text(out_dir / "two_view.json", _dump_json(report))
    _atomic_write_text(out_dir / "two_view.md", md)
    written = [out_dir / "two_view.md", out_dir / "two_view.json"]
    if any(c["task"] == "two_view" for c in cells):
        plot_auc(cells, out_dir / "two_view_auc.png")
        written.append(out_dir / "two_view_auc.png")
    print()
    print(md)
    print(f"wrote {', '.join(map(str, written))} in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
