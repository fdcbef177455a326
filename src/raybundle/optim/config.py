"""Which parameters of a ``BundleProblem`` bundle adjustment varies, and how it treats the gauge."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from raybundle.camera.models import get_camera_model
from raybundle.scene.bundle_problem import BundleProblem

__all__ = ["BundleConfig", "Gauge"]


class Gauge(Enum):
    """How the seven-degree similarity gauge of a problem with nothing fixed is handled.

    FREE: leave it free, as Ceres's bundle_adjuster does. The Levenberg–Marquardt damping keeps the
    normal equations positive definite, and the function tolerance stops the solve once the cost no longer
    falls, instead of drifting along the gauge directions.
    FIX_FIRST_POSE: hold the first image's pose constant (removes six of the seven directions; the scale is
    left to the damping).
    """

    FREE = "free"
    FIX_FIRST_POSE = "fix_first_pose"


@dataclass
class BundleConfig:
    """Which parameters are variable.

    constant_poses: image indices whose pose is held.
    constant_intrinsics: camera index -> parameter names (or indices) held for that camera; the key
    ``"*"`` applies to every camera. Example: ``{"*": ["cx", "cy"]}`` refines focal length and distortion.
    constant_points: point indices held.
    gauge: see ``Gauge``.
    """

    constant_poses: set[int] = field(default_factory=set)
    constant_intrinsics: dict = field(default_factory=dict)
    constant_points: set[int] = field(default_factory=set)
    gauge: Gauge = Gauge.FREE

    def check(self, problem: BundleProblem) -> None:
        for i in self.constant_poses:
            if not 0 <= i < problem.num_images:
                raise ValueError(f"constant_poses names image {i}, out of range [0, {problem.num_images})")
        for i in self.constant_points:
            if not 0 <= i < problem.num_points:
                raise ValueError(f"constant_points names point {i}, out of range [0, {problem.num_points})")
        for key in self.constant_intrinsics:
            if key != "*" and not (isinstance(key, int) and 0 <= key < problem.num_cameras):
                raise ValueError(f"constant_intrinsics has key {key!r}: expected '*' or a camera index")
        for c in range(problem.num_cameras):
            self.intrinsic_mask(problem, c)

    def intrinsic_mask(self, problem: BundleProblem, camera: int) -> np.ndarray:
        """(K,) bool: True where the camera's parameter is variable."""
        spec = get_camera_model(problem.cameras[camera].model)
        mask = np.ones(spec.num_params, dtype=bool)
        for key in ("*", camera):
            for name in self.constant_intrinsics.get(key, ()):
                if isinstance(name, str):
                    if name not in spec.param_names:
                        if key == "*":
                            continue  # '*' may name a parameter that some models lack (cx for BAL)
                        raise ValueError(f"camera {camera} ({spec.name}) has no parameter {name!r}")
                    mask[spec.param_names.index(name)] = False
                else:
                    mask[int(name)] = False
        return mask

    def pose_mask(self, problem: BundleProblem) -> np.ndarray:
        """(I,) bool: True where the image pose is variable."""
        mask = np.ones(problem.num_images, dtype=bool)
        mask[list(self.constant_poses)] = False
        if self.gauge is Gauge.FIX_FIRST_POSE and problem.num_images:
            mask[0] = False
        return mask

    def point_mask(self, problem: BundleProblem) -> np.ndarray:
        """(P,) bool: True where the point is variable."""
        mask = np.ones(problem.num_points, dtype=bool)
        mask[list(self.constant_points)] = False
        return mask
