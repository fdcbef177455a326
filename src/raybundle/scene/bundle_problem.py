"""What bundle adjustment optimises: cameras, image poses, points and the observations that tie them.

The objective is 0.5·Σ_k ρ(‖(π(camera_k, cam_from_world_k · X_k) − x_k) / σ_k‖²), as in Ceres; which parameters
are held constant is the adjuster's ``raybundle.optim.config.BundleConfig``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from raybundle._validation import as_array, check_indices
from raybundle.camera.camera import Camera

__all__ = ["BundleProblem", "Observations"]


@dataclass
class Observations:
    """2D measurements of 3D points: observation k sees ``point[k]`` in ``image[k]`` at ``xy[k]``.

    image (M,) int, point (M,) int, xy (M, 2) pixels, sigma (M,) pixel standard deviation or None for 1.
    """

    image: np.ndarray
    point: np.ndarray
    xy: np.ndarray
    sigma: np.ndarray | None = field(default=None)

    def __len__(self) -> int:
        return int(self.image.shape[0])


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

    def observation_depths(self) -> np.ndarray:
        """Depth (M,) of each observation's point in its image's camera frame, (R·X + t)_z; a point in front of
        the camera that sees it has a positive depth (cheirality)."""
        from raybundle.geometry.rotation import rotvec_to_matrix

        obs = self.observations
        if len(obs) == 0:
            return np.zeros(0)
        R = rotvec_to_matrix(self.cam_from_world[:, :3])  # (I, 3, 3)
        rows = R[obs.image, 2, :]  # (M, 3): the z row of each observation's rotation
        return np.einsum("mj,mj->m", rows, self.points[obs.point]) + self.cam_from_world[obs.image, 5]

    def points_behind(self) -> np.ndarray:
        """Mask (P,) of the points that lie behind (or on the plane of) at least one camera observing them."""
        behind = np.zeros(self.num_points, dtype=bool)
        depths = self.observation_depths()
        behind[self.observations.point[~(depths > 0)]] = True
        return behind

    def without_points(self, drop: np.ndarray) -> BundleProblem:
        """A new problem without the points of mask ``drop`` (P,) and their observations; images and cameras are
        kept, even if they lose every observation (their indices stay valid)."""
        keep = ~np.asarray(drop, dtype=bool)
        new_index = np.cumsum(keep) - 1
        obs = self.observations
        kept = keep[obs.point]
        return BundleProblem(
            cameras=copy.deepcopy(self.cameras),
            image_camera=self.image_camera.copy(),
            cam_from_world=self.cam_from_world.copy(),
            points=self.points[keep].copy(),
            observations=Observations(image=obs.image[kept].copy(), point=new_index[obs.point[kept]],
                                      xy=obs.xy[kept].copy(),
                                      sigma=None if obs.sigma is None else obs.sigma[kept].copy()),
        )
