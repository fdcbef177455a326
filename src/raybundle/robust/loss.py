"""Robust losses ρ applied to squared residual norms, with Ceres's names and definitions.

The bundle adjuster applies them with Triggs' correction (Triggs et al., "Bundle Adjustment — A Modern
Synthesis", 2000, §4.3; Ceres's ``Corrector``): residuals and Jacobians are rescaled so that the Gauss–Newton
model of the robustified cost has the right gradient, which makes each step an IRLS step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.robust import _kernels


@dataclass(frozen=True)
class Loss:
    """A robust loss: ``name`` in ``LOSSES`` and its scale ``a`` (the residual norm where it turns robust)."""

    name: str = "trivial"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in LOSSES:
            raise ValueError(f"unknown loss {self.name!r}; known: {', '.join(LOSSES)}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"loss scale must be positive and finite, got {self.scale}")

    @property
    def kernel_id(self) -> int:
        return LOSSES[self.name]

    def evaluate(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ρ, ρ', ρ'' of squared norms s (N,)."""
        s = np.asarray(s, dtype=np.float64)
        out = np.array([_kernels.loss_rho(self.kernel_id, self.scale, float(v)) for v in s.ravel()])
        out = out.reshape((*s.shape, 3)) if out.size else np.zeros((*s.shape, 3))
        return out[..., 0], out[..., 1], out[..., 2]

    @classmethod
    def parse(cls, text: str) -> Loss:
        """Parse ``trivial`` or ``NAME:SCALE`` (e.g. ``huber:1.0``), as on the command line."""
        name, _, scale = text.partition(":")
        if name == "trivial" and not scale:
            return cls()
        if not scale:
            raise ValueError(f"loss {text!r} needs a scale, as in {name}:1.0")
        try:
            value = float(scale)
        except ValueError:
            raise ValueError(f"loss scale {scale!r} is not a number") from None
        return cls(name, value)


LOSSES: dict[str, int] = {
    "trivial": _kernels.TRIVIAL,
    "huber": _kernels.HUBER,
    "soft_l1": _kernels.SOFT_L1,
    "cauchy": _kernels.CAUCHY,
    "arctan": _kernels.ARCTAN,
    "tukey": _kernels.TUKEY,
}
