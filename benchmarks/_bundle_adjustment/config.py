"""The bundle-adjustment benchmark's settings: problems, solvers, stopping rules, tolerances and targets."""

from __future__ import annotations

from pathlib import Path

from _common import datasets_dir, thread_env

THREADS = 2
THREAD_ENV = thread_env(THREADS)
MAX_NUM_ITERATIONS = 100
CERES_FUNCTION_TOLERANCE = 1e-6  # Ceres's default; raybundle's SolverOptions default is the same
INITIAL_COST_RTOL = 1e-6
DENSE_SCHUR_MAX_UNKNOWNS = 5000  # skip dense_schur when the reduced camera system is larger
BAL_CAMERA_UNKNOWNS = 9  # 6 pose + f, k1, k2 per BAL camera (one camera per image)
TOLERANCES = {"1%": 1e-2, "0.1%": 1e-3}
ZERO_RESIDUAL_RTOL = 1e-9  # best cost below this fraction of the initial cost: a zero-residual problem
OTHER_LOAD_WARN = 0.10  # note runs during which other processes used more than this fraction of the CPUs
STARTUP_RUNS = 5
STARTUP_TARGET_S = 1.5
PLOT_PROBLEM = "ladybug-49"

# name -> BAL file, or synthetic options (ring layout, BAL camera model, seed 0).
BAL_PROBLEMS = {
    "dubrovnik-1-1": "dubrovnik-1-1-pre.txt",
    "dubrovnik-3-7": "dubrovnik-3-7-pre.txt",
    "dubrovnik-3-7-18": "dubrovnik-3-7-18-pre.txt",
    "ladybug-shrink": "ladybug-problem-49-7776-pre-shrink-1800.txt",
    "ladybug-49": "ladybug-problem-49-7776-pre.txt",
}
SYNTHETIC_PROBLEMS = {
    "syn-50": {"num_cameras": 50, "num_points": 5_000},
    "syn-200": {"num_cameras": 200, "num_points": 20_000},
    "syn-1000": {"num_cameras": 1000, "num_points": 100_000},
}
PROBLEMS = [*BAL_PROBLEMS, *SYNTHETIC_PROBLEMS]
QUICK_PROBLEMS = ["dubrovnik-1-1", "dubrovnik-3-7", "dubrovnik-3-7-18", "ladybug-shrink", "syn-50"]
SYNTHETIC_COMMON = {"seed": 0, "layout": "ring", "camera_model": "BAL"}
WARMUP_PROBLEM = {"num_cameras": 6, "num_points": 60, "seed": 1, "layout": "ring", "camera_model": "BAL"}

LINEAR_SOLVERS = ["dense_schur", "sparse_schur", "iterative_schur"]
RAYBUNDLE_SOLVERS = [f"raybundle-{s}" for s in LINEAR_SOLVERS]
SOLVERS = [*RAYBUNDLE_SOLVERS, "pycolmap", "scipy"]
SOLVER_LABELS = {
    "raybundle-dense_schur": "raybundle dense_schur",
    "raybundle-sparse_schur": "raybundle sparse_schur",
    "raybundle-iterative_schur": "raybundle iterative_schur",
    "pycolmap": "pycolmap/Ceres sparse Schur",
    "scipy": "SciPy Cookbook (trf + lsmr)",
}


def bal_file(name: str) -> Path:
    """The BAL file of a problem in BAL_PROBLEMS, under $RAYBUNDLE_DATASETS/bal."""
    return datasets_dir("bal") / BAL_PROBLEMS[name]
