"""Typed results of a bundle adjustment: termination, costs, per-iteration records and timings."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum


class Termination(Enum):
    """Why the solver stopped (Ceres's TerminationType)."""

    CONVERGENCE = "CONVERGENCE"
    NO_CONVERGENCE = "NO_CONVERGENCE"
    FAILURE = "FAILURE"


@dataclass
class IterationRecord:
    """One minimiser iteration; iteration 0 describes the initial point."""

    iteration: int
    cost: float
    cost_change: float
    gradient_max_norm: float
    step_norm: float
    trust_region_radius: float
    linear_solver_iterations: int
    step_is_successful: bool
    elapsed_seconds: float


@dataclass
class TimeBreakdown:
    """Seconds spent in each part of the solve."""

    evaluation: float = 0.0
    jacobian: float = 0.0
    schur: float = 0.0
    linear_solve: float = 0.0
    other: float = 0.0


@dataclass
class BundleSummary:
    """What ``bundle_adjust`` did. Costs are 0.5·Σ ρ(‖r‖²) as in Ceres; RMS errors are in pixels."""

    termination: Termination
    message: str
    initial_cost: float
    final_cost: float
    initial_rms_px: float
    final_rms_px: float
    num_cameras: int
    num_images: int
    num_points: int
    num_observations: int
    num_parameters: int
    linear_solver_type: str
    iterations: list[IterationRecord] = field(default_factory=list)
    times: TimeBreakdown = field(default_factory=TimeBreakdown)
    total_seconds: float = 0.0

    @property
    def num_iterations(self) -> int:
        return max(len(self.iterations) - 1, 0)

    @property
    def converged(self) -> bool:
        return self.termination is Termination.CONVERGENCE

    def brief_report(self) -> str:
        return (f"raybundle: {self.termination.value}, {self.num_iterations} iterations, cost "
                f"{self.initial_cost:.6e} -> {self.final_cost:.6e}, RMS {self.initial_rms_px:.3f} -> "
                f"{self.final_rms_px:.3f} px, {self.total_seconds:.2f} s ({self.message})")

    def full_report(self) -> str:
        t = self.times
        lines = [
            f"cameras {self.num_cameras}, images {self.num_images}, points {self.num_points}, "
            f"observations {self.num_observations}, parameters {self.num_parameters}",
            f"linear solver       {self.linear_solver_type}",
            f"initial cost        {self.initial_cost:.6e}   RMS {self.initial_rms_px:.4f} px",
            f"final cost          {self.final_cost:.6e}   RMS {self.final_rms_px:.4f} px",
            f"iterations          {self.num_iterations}",
            f"time (s)            total {self.total_seconds:.3f}: residuals {t.evaluation:.3f}, jacobians "
            f"{t.jacobian:.3f}, schur {t.schur:.3f}, linear solve {t.linear_solve:.3f}, other {t.other:.3f}",
            f"termination         {self.termination.value} ({self.message})",
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["termination"] = self.termination.value
        out["num_iterations"] = self.num_iterations
        return out


TABLE_HEADER = "iter      cost      cost_change  |gradient|   |step|    tr_radius   ls_iter  iter_time  total_time"


def format_iteration(rec: IterationRecord, previous_elapsed: float) -> str:
    """One Ceres-style table row."""
    return (f"{rec.iteration:4d} {rec.cost:12.6e} {rec.cost_change:12.2e} {rec.gradient_max_norm:10.2e} "
            f"{rec.step_norm:9.2e} {rec.trust_region_radius:11.2e} {rec.linear_solver_iterations:8d} "
            f"{rec.elapsed_seconds - previous_elapsed:9.2e} {rec.elapsed_seconds:11.2e}")
