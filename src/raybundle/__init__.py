"""raybundle: photogrammetry in Python — cameras and 3D structure from photographs."""

from raybundle.camera.camera import Camera
from raybundle.io.bal import read_bal, write_bal
from raybundle.optim.bundle import bundle_adjust
from raybundle.optim.config import BundleConfig, Gauge
from raybundle.optim.options import SolverOptions
from raybundle.optim.summary import BundleSummary, IterationRecord, Termination
from raybundle.robust.loss import Loss
from raybundle.scene.bundle_problem import BundleProblem, Observations

__version__ = "0.1.0"

__all__ = [
    "BundleConfig",
    "BundleProblem",
    "BundleSummary",
    "Camera",
    "Gauge",
    "IterationRecord",
    "Loss",
    "Observations",
    "SolverOptions",
    "Termination",
    "bundle_adjust",
    "read_bal",
    "write_bal",
]
