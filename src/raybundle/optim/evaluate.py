"""Residuals and block-sparse Jacobians of a ``BundleProblem``, and the manifold update of its parameters.

The kernels work on flat arrays; this module lays the problem out for them once (variable masks, intrinsics
expanded to the general camera parameters) and applies steps: poses by the left-multiplicative update
R ← exp([δθ]×)·R, t ← t + δt; intrinsics and points additively.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.models import get_camera_model
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix
from raybundle.optim import _kernels
from raybundle.optim.config import BundleConfig
from raybundle.optim.linear.schur import SchurStructure
from raybundle.robust.loss import Loss
from raybundle.scene.bundle_problem import BundleProblem


@dataclass
class BundleState:
    """Parameter values: cam_from_world (I, 6), intrinsics (C, KMAX) zero-padded, points (P, 3). A state is never
    changed in place (a step makes a new one), so its rotation matrices are computed once and kept."""

    cam_from_world: np.ndarray
    intrinsics: np.ndarray
    points: np.ndarray
    _rotations: np.ndarray | None = field(default=None, repr=False, compare=False)

    def rotations(self) -> np.ndarray:
        """(I, 3, 3) C-contiguous rotation matrices of cam_from_world's angle-axis parts (computed on first use:
        the residuals of a trial step, then the Jacobians and the next step at the same state, share them)."""
        if self._rotations is None:
            self._rotations = np.ascontiguousarray(rotvec_to_matrix(self.cam_from_world[:, :3]).reshape(-1, 3, 3))
        return self._rotations

    def norm(self) -> float:
        return float(np.sqrt(np.sum(self.cam_from_world**2) + np.sum(self.intrinsics**2) + np.sum(self.points**2)))


@dataclass
class Linearization:
    """Robustified residuals r (M, 2) and Jacobians jc (M, 2, 6 + KV), jp (M, 2, 3) at a state."""

    r: np.ndarray
    jc: np.ndarray
    jp: np.ndarray


class BundleEvaluator:
    """Evaluates the bundle-adjustment objective of ``problem`` with ``config``'s variable set and ``loss``."""

    def __init__(self, problem: BundleProblem, config: BundleConfig, loss: Loss) -> None:
        problem.validate()
        config.check(problem)
        self.problem = problem
        self.loss = loss
        specs = [get_camera_model(c.model) for c in problem.cameras]
        kmax = max((s.num_params for s in specs), default=0)
        masks = [config.intrinsic_mask(problem, c) for c in range(problem.num_cameras)]
        kv = max((int(m.sum()) for m in masks), default=0)
        self.expand = np.zeros((problem.num_cameras, 8, kmax))
        self.expand_var = np.zeros((problem.num_cameras, 8, kv))
        for c, (spec, mask) in enumerate(zip(specs, masks, strict=True)):
            e = spec.expand
            self.expand[c, :, : spec.num_params] = e
            self.expand_var[c, :, : mask.sum()] = e[:, mask]
        self.obs_img = problem.observations.image
        self.obs_pt = problem.observations.point
        self.obs_cam = problem.image_camera[self.obs_img]
        self.xy = np.ascontiguousarray(problem.observations.xy)
        sigma = problem.observations.sigma
        self.inv_sigma = np.ones(problem.num_observations) if sigma is None else 1.0 / sigma
        self.pose_var = config.pose_mask(problem)
        self.point_var = config.point_mask(problem)
        # Points without observations would make their 3×3 block singular; they simply stay put. So do poses and
        # intrinsics that no observation touches: the reduced camera system has no block for them.
        self.point_var &= np.bincount(self.obs_pt, minlength=problem.num_points) > 0
        self.pose_var &= np.bincount(self.obs_img, minlength=problem.image_camera.shape[0]) > 0
        observed_cam = np.bincount(self.obs_cam, minlength=problem.num_cameras) > 0
        intr_size = np.array([m.sum() for m in masks], dtype=np.int64) * observed_cam
        self.structure = SchurStructure.build(np.where(self.pose_var, 6, 0), intr_size, problem.image_camera,
                                              self.obs_img, self.obs_pt, self.point_var)
        st = self.structure
        self.var_img = np.flatnonzero(self.pose_var)
        self.pose_index = st.pose_offset[self.var_img, None] + np.arange(6)  # (I_var, 6) into the camera step
        var_cam = np.flatnonzero(intr_size > 0)
        self.intr_target = (np.repeat(var_cam, intr_size[var_cam]),
                            np.concatenate([np.flatnonzero(masks[c]) for c in var_cam]).astype(np.int64)
                            if var_cam.size else np.zeros(0, dtype=np.int64))
        self.intr_index = (np.concatenate([st.intr_offset[c] + np.arange(intr_size[c]) for c in var_cam])
                           if var_cam.size else np.zeros(0, dtype=np.int64))
        self.num_parameters = st.n + 3 * int(self.point_var.sum())

    def initial_state(self) -> BundleState:
        p = self.problem
        intr = np.zeros((p.num_cameras, self.expand.shape[2]))
        for c, cam in enumerate(p.cameras):
            intr[c, : cam.params.size] = cam.params
        return BundleState(p.cam_from_world.copy(), intr, p.points.copy())

    def _general(self, state: BundleState) -> np.ndarray:
        return np.ascontiguousarray(np.einsum("cgk,ck->cg", self.expand, state.intrinsics))

    def _pose(self, state: BundleState) -> tuple[np.ndarray, np.ndarray]:
        return state.rotations(), np.ascontiguousarray(state.cam_from_world[:, 3:])

    def residuals(self, state: BundleState, loss: Loss | None = None) -> tuple[float, np.ndarray]:
        """Cost 0.5·Σρ(‖r‖²) and the whitened, unrobustified residuals (M, 2). NaN cost if undefined."""
        loss = self.loss if loss is None else loss
        rot, trans = self._pose(state)
        r = np.empty((self.obs_img.shape[0], 2))
        cost = _kernels.residuals(self._general(state), rot, trans, state.points, self.obs_img, self.obs_pt,
                                  self.obs_cam, self.xy, self.inv_sigma, loss.kernel_id, loss.scale, r)
        return float(cost), r

    def linearize(self, state: BundleState) -> Linearization:
        rot, trans = self._pose(state)
        m = self.obs_img.shape[0]
        r = np.empty((m, 2))
        jc = np.empty((m, 2, 6 + self.expand_var.shape[2]))
        jp = np.empty((m, 2, 3))
        _kernels.jacobians(self._general(state), self.expand_var, rot, trans, state.points, self.obs_img,
                           self.obs_pt, self.obs_cam, self.xy, self.inv_sigma, self.loss.kernel_id,
                           self.loss.scale, r, jc, jp)
        return Linearization(r, jc, jp)

    def plus(self, state: BundleState, dc: np.ndarray, dp: np.ndarray) -> BundleState:
        """The state moved by camera step dc (n,) and point step dp (P, 3)."""
        poses = state.cam_from_world.copy()
        if self.var_img.size:
            d = dc[self.pose_index]
            # R ← exp(δ)·R with the state's own matrices: compose_rotvecs would convert the poses again.
            poses[self.var_img, :3] = matrix_to_rotvec(rotvec_to_matrix(d[:, :3]) @ state.rotations()[self.var_img])
            poses[self.var_img, 3:] += d[:, 3:]
        intr = state.intrinsics.copy()
        intr[self.intr_target] += dc[self.intr_index]
        points = state.points + np.where(self.point_var[:, None], dp, 0.0)
        return BundleState(poses, intr, points)

    def write_back(self, state: BundleState, problem: BundleProblem) -> None:
        """Store the state's values into ``problem`` (cameras, poses, points) in place."""
        problem.cam_from_world[:] = state.cam_from_world
        problem.points[:] = state.points
        for c, cam in enumerate(problem.cameras):
            cam.params = state.intrinsics[c, : cam.params.size].copy()
