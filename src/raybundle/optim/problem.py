"""What bundle adjustment optimises: cameras, image poses, points and observations, and which are constant.

The objective is 0.5·Σ_k ρ(‖(π(camera_k, cam_from_world_k · X_k) − x_k) / σ_k‖²), as in Ceres.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from raybundle._validation import as_array, check_indices
from raybundle.types import Camera, Observations


@dataclass
class BundleProblem:
    """A bundle-adjustment problem.

    cameras: C intrinsic cameras; several images may share one.
    image_camera (I,) int: the camera of each image.
    cam_from_world (I, 6): per image the angle-axis rotation (3) then the translation (3), x_cam = R·x + t.
    points (P, 3): world points.
    observations: M measurements, each naming an image and a point.
    """

    cameras: list[Camera]
    image_camera: np.ndarray
    cam_from_world: np.ndarray
    points: np.ndarray
    observations: Observations

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check shapes, finiteness and index ranges (ValueError naming the field); normalises dtypes."""
        self.image_camera = as_array("image_camera", self.image_camera, (None,), dtype=np.int64)
        n_img = self.image_camera.shape[0]
        self.cam_from_world = as_array("cam_from_world", self.cam_from_world, (n_img, 6))
        self.points = as_array("points", self.points, (None, 3))
        obs = self.observations
        obs.image = as_array("observations.image", obs.image, (None,), dtype=np.int64)
        m = obs.image.shape[0]
        obs.point = as_array("observations.point", obs.point, (m,), dtype=np.int64)
        obs.xy = as_array("observations.xy", obs.xy, (m, 2))
        if obs.sigma is not None:
            obs.sigma = as_array("observations.sigma", obs.sigma, (m,))
            if np.any(obs.sigma <= 0):
                raise ValueError("observations.sigma must be positive")
        check_indices("image_camera", self.image_camera, len(self.cameras))
        check_indices("observations.image", obs.image, n_img)
        check_indices("observations.point", obs.point, self.points.shape[0])
        for c, cam in enumerate(self.cameras):
            if not np.all(np.isfinite(cam.params)):
                raise ValueError(f"camera {c} has a non-finite parameter: {cam.params}")

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    @property
    def num_images(self) -> int:
        return int(self.image_camera.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_observations(self) -> int:
        return len(self.observations)

    def copy(self) -> BundleProblem:
        return copy.deepcopy(self)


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
        from raybundle.camera.models import get_camera_model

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
