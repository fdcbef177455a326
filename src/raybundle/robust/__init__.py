"""Robust estimation: RANSAC with local optimisation over registered estimators, and robust loss functions."""

from raybundle.robust.loss import Loss
from raybundle.robust.ransac import (
    ESTIMATORS,
    BatchEstimator,
    Estimator,
    EstimatorFactory,
    RansacOptions,
    RansacResult,
    RefiningEstimator,
    ransac,
    register_estimator,
    required_iterations,
)

__all__ = [
    "ESTIMATORS",
    "BatchEstimator",
    "Estimator",
    "EstimatorFactory",
    "Loss",
    "RansacOptions",
    "RansacResult",
    "RefiningEstimator",
    "ransac",
    "register_estimator",
    "required_iterations",
]
