"""The intrinsic camera: a model name from ``raybundle.camera.CAMERA_MODELS`` and its parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.camera.models import get_camera_model

__all__ = ["Camera"]


@dataclass
class Camera:
    """An intrinsic camera: a model name from ``raybundle.camera.CAMERA_MODELS`` and its parameters.

    ``params`` (K,) follow COLMAP's order for COLMAP models (e.g. SIMPLE_RADIAL: f, cx, cy, k) and
    (f, k1, k2) for the BAL model. ``width`` and ``height`` are in pixels, 0 when unknown (BAL files).
    """

    model: str
    params: np.ndarray
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        spec = get_camera_model(self.model)
        self.params = np.asarray(self.params, dtype=np.float64).copy()
        if self.params.shape != (spec.num_params,):
            raise ValueError(
                f"camera model {self.model} takes {spec.num_params} parameters "
                f"({', '.join(spec.param_names)}), got shape {self.params.shape}"
            )
        if not np.all(np.isfinite(self.params)):
            raise ValueError(f"camera parameters must be finite, got {self.params}")
