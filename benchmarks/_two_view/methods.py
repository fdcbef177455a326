"""The estimators side by side: raybundle's and OpenCV's, each a function (scene, seed) -> result.

A result is {"R", "t", "mask", "seconds", "error"} (R, t None when no pose came back); "seconds" times the
estimator alone (the pose recovery included where it is part of the method).
"""

from __future__ import annotations

import dataclasses
import inspect
import time

import cv2
import numpy as np

from .config import (
    CONFIDENCE,
    EPIPOLAR_THRESHOLD_PX,
    FOCAL,
    HEIGHT,
    MAX_ITERATIONS,
    PNP_THRESHOLD_PX,
    WIDTH,
)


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

