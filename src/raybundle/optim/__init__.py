"""The non-linear least-squares engine: bundle adjustment by sparse Levenberg–Marquardt with Schur elimination."""

from raybundle.optim.bundle import bundle_adjust, estimate_memory_mb
from raybundle.optim.config import BundleConfig, Gauge
from raybundle.optim.covariance import CovarianceOptions, ParameterCovariance, parameter_covariance
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import BundleSummary, IterationRecord, Termination, TimeBreakdown

__all__ = [
    "BundleConfig",
    "BundleSummary",
    "CovarianceOptions",
    "Gauge",
    "IterationRecord",
    "ParameterCovariance",
    "SolverOptions",
    "Termination",
    "TimeBreakdown",
    "bundle_adjust",
    "estimate_memory_mb",
    "parameter_covariance",
]
