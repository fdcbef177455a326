"""Reference bundle adjusters that the raybundle benchmark runs side by side.

This module deliberately does **not** import raybundle: it is an independent
re-implementation of the BAL camera model plus thin drivers around two
well-known solvers, so that raybundle's numbers can be checked against them.

All functions work on BAL-convention arrays:

* ``cameras (C, 9)``: Rodrigues ``r1 r2 r3``, ``t1 t2 t3``, ``f``, ``k1``, ``k2``.
  ``P = R X + t``; ``p = -P[:2] / P[2]``; ``p' = f (1 + k1 |p|^2 + k2 |p|^4) p``
  (image origin at the centre, +y up, the camera looks down -z).
* ``points (P, 3)``, ``cam_idx (M,)``, ``pt_idx (M,)``, ``xy (M, 2)``.

Public API
----------
``bal_cost``       0.5 * sum of squared reprojection residuals (plain BAL formula).
``bal_residuals``  the (M, 2) residuals ``projection - xy``.
``front_mask``     observations whose point lies in front of its camera (``P_z < 0``).
``run_scipy``      the SciPy Cookbook "Large-scale bundle adjustment" setup.
``run_pycolmap``   pycolmap's Ceres bundle adjuster on the same problem.
``read_bal``       a tiny BAL text reader (used by the self-check).

Both ``run_*`` functions return a dict with the keys ``initial_cost``,
``final_cost``, ``iterations``, ``solve_seconds``, ``history``, ``cameras``,
``points`` and ``termination`` (plus a few solver-specific extras, documented
on each function).  ``history`` is a list of
``{"iteration": k, "cost": c, "elapsed_seconds": t}`` entries, one per
*accepted* point of the trust-region method (iteration 0 is the start point),
where ``k`` counts the trust-region trial steps taken so far, so ``k`` means
the same for both solvers.

Run ``python benchmarks/_peers.py [path/to/problem.txt]`` for a self-check on
a BAL problem restricted to front observations (default: ladybug-49 from
``$RAYBUNDLE_DATASETS/bal``).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

__all__ = [
    "bal_cost",
    "bal_residuals",
    "front_mask",
    "read_bal",
    "run_pycolmap",
    "run_scipy",
]

DEFAULT_PROBLEM = ("bal", "ladybug-problem-49-7776-pre.txt")  # under $RAYBUNDLE_DATASETS

# COLMAP <-> BAL camera frames: BAL looks down -z with +y up, COLMAP looks down +z with +y down.
_FLIP = np.diag([1.0, -1.0, -1.0])


# ---------------------------------------------------------------------------
# BAL camera model (SciPy Cookbook formulation, vectorised numpy)
# ---------------------------------------------------------------------------


def _as_problem(cameras, points, cam_idx, pt_idx, xy=None):
    cameras = np.ascontiguousarray(cameras, dtype=np.float64)
    points = np.ascontiguousarray(points, dtype=np.float64)
    cam_idx = np.ascontiguousarray(cam_idx, dtype=np.int64)
    pt_idx = np.ascontiguousarray(pt_idx, dtype=np.int64)
    if cameras.ndim != 2 or cameras.shape[1] != 9:
        raise ValueError(f"cameras must have shape (C, 9), got {cameras.shape}")
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (P, 3), got {points.shape}")
    if cam_idx.shape != pt_idx.shape or cam_idx.ndim != 1:
        raise ValueError("cam_idx and pt_idx must be 1-D arrays of equal length")
    if cam_idx.size and (cam_idx.min() < 0 or cam_idx.max() >= len(cameras)):
        raise ValueError("cam_idx out of range")
    if pt_idx.size and (pt_idx.min() < 0 or pt_idx.max() >= len(points)):
        raise ValueError("pt_idx out of range")
    if xy is None:
        return cameras, points, cam_idx, pt_idx
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    if xy.shape != (cam_idx.size, 2):
        raise ValueError(f"xy must have shape ({cam_idx.size}, 2), got {xy.shape}")
    return cameras, points, cam_idx, pt_idx, xy


def _rotate(points, rot_vecs):
    """Rotate ``points`` by the Rodrigues vectors ``rot_vecs`` (row-wise, Cookbook formula)."""
    theta = np.linalg.norm(rot_vecs, axis=1)[:, np.newaxis]
    with np.errstate(invalid="ignore", divide="ignore"):
        v = rot_vecs / theta
        v = np.nan_to_num(v)
    dot = np.sum(points * v, axis=1)[:, np.newaxis]
    cos_theta = np.cos(theta)
    sin_theta = np.sin(theta)
    return cos_theta * points + sin_theta * np.cross(v, points) + dot * (1 - cos_theta) * v


def _camera_points(points, camera_params):
    """``P = R X + t`` for paired rows of points and cameras."""
    return _rotate(points, camera_params[:, :3]) + camera_params[:, 3:6]


def _project(points, camera_params):
    """BAL projection of paired rows of points and cameras (Cookbook ``project``)."""
    points_proj = _camera_points(points, camera_params)
    points_proj = -points_proj[:, :2] / points_proj[:, 2, np.newaxis]
    f = camera_params[:, 6]
    k1 = camera_params[:, 7]
    k2 = camera_params[:, 8]
    n = np.sum(points_proj**2, axis=1)
    r = 1 + k1 * n + k2 * n**2
    points_proj *= (r * f)[:, np.newaxis]
    return points_proj


def bal_residuals(cameras, points, cam_idx, pt_idx, xy) -> np.ndarray:
    """Reprojection residuals ``projection - xy`` with the plain BAL formula, shape (M, 2)."""
    cameras, points, cam_idx, pt_idx, xy = _as_problem(cameras, points, cam_idx, pt_idx, xy)
    return _project(points[pt_idx], cameras[cam_idx]) - xy


def bal_cost(cameras, points, cam_idx, pt_idx, xy) -> float:
    """``0.5 * sum ||r||^2`` over all observations with the plain BAL formula.

    No robust loss and no depth test: an observation behind its camera contributes
    its (finite) residual like any other.
    """
    r = bal_residuals(cameras, points, cam_idx, pt_idx, xy)
    return float(0.5 * np.dot(r.ravel(), r.ravel()))


def front_mask(cameras, points, cam_idx, pt_idx) -> np.ndarray:
    """Bool (M,): observations whose point is in front of the camera (BAL: ``P_z < 0``)."""
    cameras, points, cam_idx, pt_idx = _as_problem(cameras, points, cam_idx, pt_idx)
    return _camera_points(points[pt_idx], cameras[cam_idx])[:, 2] < 0


# ---------------------------------------------------------------------------
# SciPy Cookbook: "Large-scale bundle adjustment in scipy"
# ---------------------------------------------------------------------------


def _cookbook_fun(params, n_cameras, n_points, camera_indices, point_indices, points_2d):
    camera_params = params[: n_cameras * 9].reshape((n_cameras, 9))
    points_3d = params[n_cameras * 9 :].reshape((n_points, 3))
    points_proj = _project(points_3d[point_indices], camera_params[camera_indices])
    return (points_proj - points_2d).ravel()


def _cookbook_sparsity(n_cameras, n_points, camera_indices, point_indices):
    """Jacobian sparsity of the Cookbook (same pattern as its ``lil_matrix`` loop, built via COO)."""
    m = camera_indices.size * 2
    n = n_cameras * 9 + n_points * 3
    obs = np.arange(camera_indices.size)
    rows = np.concatenate([2 * obs, 2 * obs + 1])
    cam_cols = camera_indices[:, None] * 9 + np.arange(9)  # (M, 9)
    pt_cols = n_cameras * 9 + point_indices[:, None] * 3 + np.arange(3)  # (M, 3)
    cols = np.hstack([cam_cols, pt_cols])  # (M, 12)
    r = np.repeat(rows, 12)
    c = np.concatenate([cols, cols]).ravel()
    return coo_matrix((np.ones(r.size, dtype=int), (r, c)), shape=(m, n)).tocsr()


def _called_from_numdiff() -> bool:
    """True when the current residual evaluation is a finite-difference probe of SciPy."""
    frame = sys._getframe(2)
    while frame is not None:
        if frame.f_code.co_filename.endswith("_numdiff.py"):
            return True
        frame = frame.f_back
    return False


def run_scipy(cameras, points, cam_idx, pt_idx, xy, max_nfev=None) -> dict:
    """SciPy Cookbook "Large-scale bundle adjustment" on a BAL problem.

    Calls ``least_squares(fun, x0, jac_sparsity=A, verbose=0, x_scale='jac',
    ftol=1e-4, method='trf', tr_solver='lsmr')`` exactly as the Cookbook does
    (2-point finite-difference Jacobian with the Cookbook's sparsity pattern;
    ``max_nfev`` is passed through, ``None`` = SciPy's default).

    History: ``fun`` is wrapped.  Evaluations made by SciPy's finite-difference
    Jacobian (``scipy.optimize._numdiff``, detected from the call stack) are not
    recorded.  Each remaining evaluation is the start point or a trust-region trial
    point; TRF accepts a trial point iff its cost ``0.5 * f @ f`` (computed the same
    way SciPy does) is strictly below the current cost, so the history holds exactly
    the evaluations at *accepted* points: ``iteration`` = number of trial steps taken
    so far (0 = start point), ``cost`` and ``elapsed_seconds`` since the start of
    ``least_squares``.

    Returns ``initial_cost``, ``final_cost`` (``res.cost``), ``iterations``
    (= ``res.nfev``: residual evaluations by the TRF loop, counting the start point
    and excluding finite-difference probes; trial steps = ``nfev - 1``), ``nfev``,
    ``njev`` (Jacobian evaluations = accepted steps + 1), ``solve_seconds`` (wall
    time of the ``least_squares`` call), ``history``, ``cameras``, ``points`` (final
    BAL arrays; points without observations are unchanged), ``termination``
    (``res.message``) and ``status``.
    """
    cameras, points, cam_idx, pt_idx, xy = _as_problem(cameras, points, cam_idx, pt_idx, xy)
    n_cameras, n_points = len(cameras), len(points)
    x0 = np.hstack((cameras.ravel(), points.ravel()))
    A = _cookbook_sparsity(n_cameras, n_points, cam_idx, pt_idx)

    history: list[dict] = []
    state = {"k": 0, "best": np.inf, "t0": 0.0}

    def fun(params, *args):
        f = _cookbook_fun(params, *args)
        if _called_from_numdiff():
            return f
        k = state["k"]
        state["k"] = k + 1
        cost = 0.5 * np.dot(f, f)
        if cost < state["best"]:  # NaN compares False: a non-finite trial is rejected by TRF too
            state["best"] = cost
            history.append(
                {"iteration": k, "cost": float(cost), "elapsed_seconds": time.perf_counter() - state["t0"]}
            )
        return f

    state["t0"] = t0 = time.perf_counter()
    res = least_squares(
        fun,
        x0,
        jac_sparsity=A,
        verbose=0,
        x_scale="jac",
        ftol=1e-4,
        method="trf",
        tr_solver="lsmr",
        max_nfev=max_nfev,
        args=(n_cameras, n_points, cam_idx, pt_idx, xy),
    )
    solve_seconds = time.perf_counter() - t0

    initial_cost = history[0]["cost"] if history else bal_cost(cameras, points, cam_idx, pt_idx, xy)
    return {
        "initial_cost": float(initial_cost),
        "final_cost": float(res.cost),
        "iterations": int(res.nfev),
        "nfev": int(res.nfev),
        "njev": int(res.njev) if res.njev is not None else None,
        "solve_seconds": solve_seconds,
        "history": history,
        "cameras": res.x[: n_cameras * 9].reshape(n_cameras, 9).copy(),
        "points": res.x[n_cameras * 9 :].reshape(n_points, 3).copy(),
        "termination": str(res.message),
        "status": int(res.status),
    }


# ---------------------------------------------------------------------------
# pycolmap (COLMAP's Ceres bundle adjuster)
# ---------------------------------------------------------------------------


@contextlib.contextmanager
def _capture_fd1(sink: dict):
    """Capture everything written to file descriptor 1 (C/C++ stdout) into ``sink["text"]``.

    Ceres prints its per-iteration table with ``std::cout``; with the default
    ``sync_with_stdio`` that goes through C ``stdout``, so ``fflush(NULL)`` is called
    before the descriptor is restored.
    """
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - non-POSIX
        libc = None
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield
        finally:
            if libc is not None:
                libc.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            sink["text"] = tmp.read().decode("utf-8", errors="replace")


_CERES_COLUMNS = (
    "iteration",
    "cost",
    "cost_change",
    "gradient_norm",
    "step_norm",
    "relative_decrease",
    "trust_region_radius",
    "linear_solver_iterations",
    "iteration_time_in_seconds",
    "cumulative_time_in_seconds",
)


def _parse_ceres_progress(text: str) -> list[dict]:
    """Parse Ceres' trust-region progress table (``minimizer_progress_to_stdout``)."""
    rows = []
    for line in text.splitlines():
        tok = line.split()
        if len(tok) != len(_CERES_COLUMNS) or not tok[0].isdigit():
            continue
        try:
            vals = [float(v) for v in tok]
        except ValueError:
            continue
        row = dict(zip(_CERES_COLUMNS, vals, strict=True))
        row["iteration"] = int(row["iteration"])
        row["linear_solver_iterations"] = int(row["linear_solver_iterations"])
        rows.append(row)
    return rows


def _bal_to_reconstruction(pycolmap, cameras, points, cam_idx, pt_idx, xy):
    """BAL arrays -> pycolmap.Reconstruction (camera/image ids c+1, point ids returned)."""
    rec = pycolmap.Reconstruction()
    # Image size only matters for bookkeeping (the principal point is explicit and fixed at 0):
    # make it contain every observation around the centre.
    half = np.abs(xy).max(axis=0) if xy.size else np.ones(2)
    width, height = (2 * np.ceil(half) + 2).astype(int)
    rmats = Rotation.from_rotvec(cameras[:, :3]).as_matrix()
    obs_in_image = np.empty(cam_idx.size, dtype=np.int64)
    for c in range(len(cameras)):
        f, k1, k2 = cameras[c, 6:9]
        cam = pycolmap.Camera(
            camera_id=c + 1,
            model="RADIAL",
            width=int(width),
            height=int(height),
            params=[f, 0.0, 0.0, k1, k2],
        )
        rec.add_camera_with_trivial_rig(cam)
        sel = np.flatnonzero(cam_idx == c)
        obs_in_image[sel] = np.arange(sel.size)
        # BAL (x, y) with +y up -> COLMAP pixel (x, -y) with +y down. COLMAP's projection adds
        # no 0.5 pixel offset (that convention only lives in its feature extraction), so with
        # the principal point at 0 the residuals are identical up to the sign of y.
        keypoints = np.column_stack([xy[sel, 0], -xy[sel, 1]]) if sel.size else np.zeros((0, 2))
        img = pycolmap.Image(name=f"bal_{c}", keypoints=keypoints, camera_id=c + 1, image_id=c + 1)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(_FLIP @ rmats[c]), _FLIP @ cameras[c, 3:6])
        rec.add_image_with_trivial_frame(img, pose)

    point_ids = np.full(len(points), -1, dtype=np.int64)
    order = np.argsort(pt_idx, kind="stable")
    bounds = np.searchsorted(pt_idx[order], np.arange(len(points) + 1))
    for j in range(len(points)):
        sel = order[bounds[j] : bounds[j + 1]]
        if sel.size == 0:
            continue  # no observation: not part of the problem, returned unchanged
        track = pycolmap.Track(
            [pycolmap.TrackElement(int(cam_idx[m]) + 1, int(obs_in_image[m])) for m in sel]
        )
        point_ids[j] = rec.add_point3D(points[j], track)
    return rec, point_ids


def _reconstruction_to_bal(rec, cameras, points, point_ids):
    cams_out = cameras.copy()
    for c in range(len(cameras)):
        cam = rec.camera(c + 1)
        params = np.asarray(cam.params, dtype=np.float64)
        if params[1] != 0.0 or params[2] != 0.0:
            raise AssertionError(f"pycolmap moved the principal point of camera {c}: {params[1:3]}")
        cfw = rec.image(c + 1).cam_from_world()
        r_bal = _FLIP @ np.asarray(cfw.rotation.matrix())
        t_bal = _FLIP @ np.asarray(cfw.translation)
        cams_out[c, :3] = Rotation.from_matrix(r_bal).as_rotvec()
        cams_out[c, 3:6] = t_bal
        cams_out[c, 6:9] = params[[0, 3, 4]]
    pts_out = points.copy()
    for j in np.flatnonzero(point_ids >= 0):
        pts_out[j] = rec.point3D(int(point_ids[j])).xyz
    return cams_out, pts_out


def run_pycolmap(
    cameras,
    points,
    cam_idx,
    pt_idx,
    xy,
    threads=2,
    max_num_iterations=100,
    function_tolerance=None,
) -> dict:
    """pycolmap's Ceres bundle adjustment on a BAL problem.

    The problem becomes a ``pycolmap.Reconstruction``: one RADIAL camera per BAL camera
    (params ``[f, cx=0, cy=0, k1, k2]``, trivial rig), one image per camera with
    ``cam_from_world = (diag(1,-1,-1) R, diag(1,-1,-1) t)``, observations ``(x, -y)``,
    one Point3D per observed BAL point.  Refined: poses, 3D points, focal length and
    the extra (k1, k2) parameters; the principal point is held constant
    (``refine_principal_point=False``); no gauge is fixed (as in BAL/Ceres examples).
    Solver: Ceres trust region (Levenberg-Marquardt), ``SPARSE_SCHUR`` (COLMAP's
    automatic solver choice is switched off; it would pick DENSE_SCHUR for <= 50
    images), trivial loss, ``num_threads=threads`` (COLMAP's
    ``min_num_residuals_for_cpu_multi_threading`` is set to 0, otherwise problems
    under 50k residuals are forced to one thread), ``max_num_iterations``, and
    ``function_tolerance`` if given (else pycolmap's default, 0.0; gradient tolerance
    stays at pycolmap's 1e-4 and parameter tolerance at 0).

    The caller must pass observations that are all in front of their cameras
    (see ``front_mask``): COLMAP gives a point behind the camera a zero residual.
    Raises AssertionError unless the initial cost evaluated by Ceres equals
    ``bal_cost`` to 1e-6 relative.

    History: pycolmap 4.2.1 does not bind ``Solver::Summary::iterations`` nor
    iteration callbacks, so Ceres' own progress table
    (``minimizer_progress_to_stdout=True``) is captured from file descriptor 1 and
    parsed.  ``history`` holds the accepted iterations (iteration 0 plus every step
    with ``tr_ratio > min_relative_decrease``); the printed costs have 7 significant
    digits, the first/last entries are replaced by Ceres' exact initial/final cost.
    ``elapsed_seconds`` = time from the start of ``solve_seconds`` to the call of
    ``solve()`` plus Ceres' ``cumulative_time_in_seconds`` (time since ``Solve()``).
    All parsed rows, rejected steps included, are in ``ceres_iterations``.

    Returns ``initial_cost`` (bal_cost of the inputs), ``final_cost`` (bal_cost of the
    returned arrays), ``iterations`` (Ceres minimizer iterations after iteration 0,
    i.e. trust-region steps, the quantity ``max_num_iterations`` bounds),
    ``solve_seconds`` (wall time of building the Ceres problem + ``solve()``; the
    conversion to a Reconstruction is in ``setup_seconds``), ``history``,
    ``cameras``, ``points`` (BAL convention; unobserved points unchanged),
    ``termination`` (Ceres termination type and message) and extras:
    ``ceres_initial_cost``, ``ceres_final_cost``, ``num_successful_steps``,
    ``num_unsuccessful_steps``, ``num_threads_used``, ``linear_solver_type_used``,
    ``ceres_total_seconds``, ``ceres_iterations``.
    """
    import pycolmap
    import pycolmap.pyceres as pyceres

    cameras, points, cam_idx, pt_idx, xy = _as_problem(cameras, points, cam_idx, pt_idx, xy)
    reference_initial = bal_cost(cameras, points, cam_idx, pt_idx, xy)

    t_setup = time.perf_counter()
    rec, point_ids = _bal_to_reconstruction(pycolmap, cameras, points, cam_idx, pt_idx, xy)
    setup_seconds = time.perf_counter() - t_setup

    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    options.refine_focal_length = True
    options.refine_extra_params = True
    options.refine_principal_point = False
    options.refine_points3D = True
    options.refine_rig_from_world = True
    options.ceres.loss_function_type = pycolmap.LossFunctionType.TRIVIAL
    options.ceres.use_gpu = False
    options.ceres.auto_select_solver_type = False
    options.ceres.min_num_residuals_for_cpu_multi_threading = 0
    solver = options.ceres.solver_options  # a reference into `options`
    solver.linear_solver_type = pyceres.LinearSolverType.SPARSE_SCHUR
    solver.num_threads = int(threads)
    solver.max_num_iterations = int(max_num_iterations)
    if function_tolerance is not None:
        solver.function_tolerance = float(function_tolerance)
    solver.minimizer_progress_to_stdout = True
    solver.logging_type = pyceres.LoggingType.PER_MINIMIZER_ITERATION
    min_relative_decrease = solver.min_relative_decrease

    config = pycolmap.BundleAdjustmentConfig()
    for c in range(len(cameras)):
        config.add_image(c + 1)

    captured: dict = {}
    t0 = time.perf_counter()
    adjuster = pycolmap.create_default_bundle_adjuster(options, config, rec)
    with _capture_fd1(captured):
        t_call = time.perf_counter()
        summary = adjuster.solve()
    solve_seconds = time.perf_counter() - t0
    offset = t_call - t0
    ceres = summary.ceres_summary

    ceres_initial = float(ceres.initial_cost)
    rel_diff = abs(ceres_initial - reference_initial) / max(abs(reference_initial), 1e-300)
    if not rel_diff <= 1e-6:
        n_front = int(front_mask(cameras, points, cam_idx, pt_idx).sum())
        raise AssertionError(
            f"pycolmap/Ceres initial cost {ceres_initial!r} != bal_cost {reference_initial!r} "
            f"(rel. diff {rel_diff:.3e}); "
            f"{n_front}/{cam_idx.size} observations are in front of their cameras, "
            f"Ceres used {ceres.num_residuals} residuals"
        )

    cams_out, pts_out = _reconstruction_to_bal(rec, cameras, points, point_ids)
    final_cost = bal_cost(cams_out, pts_out, cam_idx, pt_idx, xy)

    rows = _parse_ceres_progress(captured.get("text", ""))
    for row in rows:
        row["step_is_successful"] = row["iteration"] == 0 or row["relative_decrease"] > min_relative_decrease
    history = [
        {
            "iteration": row["iteration"],
            "cost": row["cost"],
            "elapsed_seconds": offset + row["cumulative_time_in_seconds"],
        }
        for row in rows
        if row["step_is_successful"]
    ]
    if history:
        history[0]["cost"] = ceres_initial
        history[-1]["cost"] = float(ceres.final_cost)
    else:  # progress table unavailable: fall back to the two points the summary knows
        history = [
            {"iteration": 0, "cost": ceres_initial, "elapsed_seconds": offset},
            {
                "iteration": ceres.num_successful_steps + ceres.num_unsuccessful_steps - 1,
                "cost": float(ceres.final_cost),
                "elapsed_seconds": offset + float(ceres.total_time_in_seconds),
            },
        ]

    return {
        "initial_cost": reference_initial,
        "final_cost": final_cost,
        "iterations": int(ceres.num_successful_steps + ceres.num_unsuccessful_steps - 1),
        "solve_seconds": solve_seconds,
        "setup_seconds": setup_seconds,
        "history": history,
        "cameras": cams_out,
        "points": pts_out,
        "termination": f"{ceres.termination_type.name}: {ceres.message}",
        "ceres_initial_cost": ceres_initial,
        "ceres_final_cost": float(ceres.final_cost),
        "num_successful_steps": int(ceres.num_successful_steps),
        "num_unsuccessful_steps": int(ceres.num_unsuccessful_steps),
        "num_threads_used": int(ceres.num_threads_used),
        "linear_solver_type_used": ceres.linear_solver_type_used.name,
        "ceres_total_seconds": float(ceres.total_time_in_seconds),
        "ceres_iterations": rows,
    }


# ---------------------------------------------------------------------------
# Self-check
# ---------------------------------------------------------------------------


def read_bal(path):
    """Read a BAL text file -> ``(cameras, points, cam_idx, pt_idx, xy)``."""
    tokens = Path(path).read_text().split()
    n_cam, n_pt, n_obs = (int(v) for v in tokens[:3])
    expected = 3 + 4 * n_obs + 9 * n_cam + 3 * n_pt
    if len(tokens) != expected:
        raise ValueError(f"{path}: expected {expected} tokens, found {len(tokens)}")
    obs = np.array(tokens[3 : 3 + 4 * n_obs], dtype=np.float64).reshape(n_obs, 4)
    off = 3 + 4 * n_obs
    cameras = np.array(tokens[off : off + 9 * n_cam], dtype=np.float64).reshape(n_cam, 9)
    points = np.array(tokens[off + 9 * n_cam :], dtype=np.float64).reshape(n_pt, 3)
    return cameras, points, obs[:, 0].astype(np.int64), obs[:, 1].astype(np.int64), obs[:, 2:].copy()


def self_check(path=None, threads=2) -> dict:
    """Run both peers on the front observations of a BAL problem (default: ladybug-49) and print a summary."""
    if path is None:
        from _common import datasets_dir  # standard library only; beside this file

        path = datasets_dir(*DEFAULT_PROBLEM)
    cameras, points, cam_idx, pt_idx, xy = read_bal(path)
    front = front_mask(cameras, points, cam_idx, pt_idx)
    cam_idx, pt_idx, xy = cam_idx[front], pt_idx[front], xy[front]
    print(
        f"{Path(path).name}: {len(cameras)} cameras, {len(points)} points, "
        f"{front.sum()}/{front.size} observations in front"
    )
    results = {}
    for name, runner in (
        ("pycolmap", lambda: run_pycolmap(cameras, points, cam_idx, pt_idx, xy, threads=threads)),
        ("scipy", lambda: run_scipy(cameras, points, cam_idx, pt_idx, xy)),
    ):
        res = runner()
        check = bal_cost(res["cameras"], res["points"], cam_idx, pt_idx, xy)
        assert abs(check - res["final_cost"]) <= 1e-9 * abs(check), (name, check, res["final_cost"])
        h = res["history"]
        print(
            f"  {name:8s} initial {res['initial_cost']:.6e}  final {res['final_cost']:.6e}  "
            f"iterations {res['iterations']:4d}  solve {res['solve_seconds']:6.2f} s  "
            f"history {len(h)} pts (last it {h[-1]['iteration']}, {h[-1]['elapsed_seconds']:.2f} s)  "
            f"[{res['termination']}]"
        )
        results[name] = res
    ratio = results["scipy"]["final_cost"] / results["pycolmap"]["final_cost"]
    print(f"  scipy final / pycolmap final = {ratio:.5f}")
    return results


if __name__ == "__main__":
    self_check(sys.argv[1] if len(sys.argv) > 1 else None)
