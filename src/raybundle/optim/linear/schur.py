"""The reduced camera system of bundle adjustment: its block-sparse structure and its assembly.

Parameters on the camera side are grouped in blocks: one pose block (6) per variable image and one block of
variable intrinsics per camera that has any. Each observation touches at most two blocks (its image's pose and
its camera's intrinsics). The structure is computed once per problem; each Levenberg–Marquardt trial then
eliminates the points and assembles S into the same storage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from raybundle.optim.linear import _kernels


def _csr_of(keys: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Group item ids by key (0..n-1): pointer array (n+1,) and the ids sorted by key (stable)."""
    order = np.argsort(keys, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=ptr[1:])
    return ptr, order.astype(np.int64)


@dataclass
class SchurStructure:
    """Block layout of the reduced camera system and the index maps the kernels need.

    bsize (B,), boff (B,): size and offset of each block in the reduced vector of length ``n``.
    obs_blocks (M, 2): the block holding the observation's pose (columns 0..bsize of its camera-side Jacobian)
    and the block of its camera's own intrinsics (columns 6..6+bsize), −1 where there is none.
    pt_ptr (P+1,), pt_obs (M,): the observations of each point. bo_ptr, bo_obs, bo_side: the observations of
    each block and which side (0 pose, 1 intrinsics) touches it. row_ptr, col, slot: the upper block pattern of
    S and where each block starts in the flat storage of ``storage_size`` values.
    """

    bsize: np.ndarray
    boff: np.ndarray
    n: int
    obs_blocks: np.ndarray
    obs_pt: np.ndarray
    pt_ptr: np.ndarray
    pt_obs: np.ndarray
    point_var: np.ndarray
    bo_ptr: np.ndarray
    bo_obs: np.ndarray
    bo_side: np.ndarray
    row_ptr: np.ndarray
    col: np.ndarray
    slot: np.ndarray
    storage_size: int
    diag_index: np.ndarray  # (n,) position in storage of each diagonal entry of S
    row_order: np.ndarray  # block rows interleaved first/last, to balance the upper-triangular work
    obs_pos: np.ndarray  # (M,) position of each observation in pt_obs
    pair_ptr: np.ndarray  # (K+1,) observation pairs of each block of the pattern, grouped:
    pair_e: np.ndarray  # positions in pt_obs of the pair's observations (int32),
    pair_f: np.ndarray
    pair_side: np.ndarray  # and which side of each touches the block (2·side_e + side_f)
    self_ptr: np.ndarray  # (K+1,) the same for single observations touching both blocks (the Jcᵀ·Jc term):
    self_pos: np.ndarray  # position in pt_obs
    self_side: np.ndarray
    pose_offset: np.ndarray  # (I,) start of each image's pose step in the reduced vector, −1 if constant
    intr_offset: np.ndarray  # (C,) start of each camera's intrinsics step, −1 if constant

    @classmethod
    def build(cls, pose_block_size: np.ndarray, intr_block_size: np.ndarray, image_camera: np.ndarray,
              obs_img: np.ndarray, obs_pt: np.ndarray, point_var: np.ndarray) -> SchurStructure:
        """pose_block_size (I,) 6 or 0; intr_block_size (C,) ≥ 0; image_camera (I,); obs indices (M,); point_var (P,).

        A camera used by a single image with a variable pose shares that image's block (pose then intrinsics,
        as in BAL problems), so each observation touches one block; shared cameras get blocks of their own.
        """
        num_img, num_cam = pose_block_size.shape[0], intr_block_size.shape[0]
        users = np.bincount(image_camera, minlength=num_cam)
        owner = np.full(num_cam, -1, dtype=np.int64)
        owner[image_camera] = np.arange(num_img)
        merged = (users == 1) & (intr_block_size > 0)
        merged &= pose_block_size[np.maximum(owner, 0)] > 0
        var_img = np.flatnonzero(pose_block_size > 0)
        own_cam = np.flatnonzero((intr_block_size > 0) & ~merged)
        pose_block = np.full(num_img, -1, dtype=np.int64)
        pose_block[var_img] = np.arange(var_img.size)
        size_of_image_block = pose_block_size[var_img].astype(np.int64)
        merged_cams = np.flatnonzero(merged)
        size_of_image_block[pose_block[owner[merged_cams]]] += intr_block_size[merged_cams]
        bsize = np.concatenate([size_of_image_block, intr_block_size[own_cam]]).astype(np.int64)
        num_blocks = bsize.size
        boff = np.zeros(num_blocks, dtype=np.int64)
        if num_blocks:
            boff[1:] = np.cumsum(bsize)[:-1]
        intr_block = np.full(num_cam, -1, dtype=np.int64)
        intr_block[own_cam] = var_img.size + np.arange(own_cam.size)
        # Where each parameter group starts in the reduced vector (−1: constant).
        pose_offset = np.full(num_img, -1, dtype=np.int64)
        pose_offset[var_img] = boff[pose_block[var_img]]
        intr_offset = np.full(num_cam, -1, dtype=np.int64)
        intr_offset[own_cam] = boff[intr_block[own_cam]]
        intr_offset[merged_cams] = boff[pose_block[owner[merged_cams]]] + 6
        obs_cam = image_camera[obs_img]
        obs_blocks = np.column_stack([pose_block[obs_img], intr_block[obs_cam]]).astype(np.int64)

        pt_ptr, pt_obs = _csr_of(obs_pt, point_var.shape[0])
        obs_pos = np.empty_like(pt_obs)
        obs_pos[pt_obs] = np.arange(pt_obs.size)
        flat_blocks = obs_blocks.ravel()
        touching = flat_blocks >= 0
        bo_ptr, order = _csr_of(flat_blocks[touching], num_blocks)
        ids = np.flatnonzero(touching)[order]
        bo_obs, bo_side = ids // 2, ids % 2

        # All coupling observation pairs, grouped by block pair (a, b): the groups are S's upper pattern.
        raw, pair_e, pair_f, pair_side = _kernels.observation_pairs(obs_blocks, pt_ptr, pt_obs, point_var,
                                                                    max(num_blocks, 1))
        order = np.argsort(raw, kind="stable")
        raw, pair_e, pair_f, pair_side = raw[order], pair_e[order], pair_f[order], pair_side[order]
        starts = np.flatnonzero(np.r_[True, raw[1:] != raw[:-1]]) if raw.size else np.zeros(0, dtype=np.int64)
        keys = raw[starts]
        pair_ptr = np.append(starts, raw.size).astype(np.int64)
        group = np.repeat(np.arange(keys.size), np.diff(pair_ptr))
        own = pair_e == pair_f
        self_ptr = np.zeros(keys.size + 1, dtype=np.int64)
        np.cumsum(np.bincount(group[own], minlength=keys.size), out=self_ptr[1:])
        pairs = (pair_ptr, pair_e, pair_f, pair_side, self_ptr, pair_e[own], pair_side[own])
        rows, cols = keys // max(num_blocks, 1), keys % max(num_blocks, 1)
        row_ptr = np.zeros(num_blocks + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=num_blocks), out=row_ptr[1:])
        sizes = bsize[rows] * bsize[cols]
        slot = np.zeros(keys.size, dtype=np.int64)
        if keys.size:
            slot[1:] = np.cumsum(sizes)[:-1]
        # a ≤ b and the pattern always holds (a, a), so it comes first in its row.
        diag_of = np.repeat(slot[row_ptr[:-1]], bsize)
        within = np.arange(bsize.sum()) - np.repeat(boff, bsize)
        diag_index = diag_of + within * (np.repeat(bsize, bsize) + 1)
        row_order = np.empty(num_blocks, dtype=np.int64)
        row_order[0::2] = np.arange((num_blocks + 1) // 2)
        row_order[1::2] = np.arange(num_blocks - 1, (num_blocks + 1) // 2 - 1, -1)
        return cls(bsize, boff, int(bsize.sum()), obs_blocks, obs_pt.astype(np.int64), pt_ptr, pt_obs,
                   point_var.astype(np.bool_), bo_ptr, bo_obs.astype(np.int64), bo_side.astype(np.int64),
                   row_ptr, cols.astype(np.int64), slot, int(sizes.sum()), diag_index.astype(np.int64), row_order,
                   obs_pos, *pairs, pose_offset, intr_offset)

    @property
    def num_blocks(self) -> int:
        return int(self.bsize.shape[0])

    def scalar_pattern(self, full: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, storage index) of every scalar of S: the upper triangle, or both if ``full``."""
        block_rows = np.repeat(np.arange(self.num_blocks), np.diff(self.row_ptr))
        na, nb = self.bsize[block_rows], self.bsize[self.col]
        idx = np.arange(self.storage_size)
        pair = np.repeat(np.arange(self.col.size), na * nb)
        ii, jj = np.divmod(idx - self.slot[pair], nb[pair])
        rows = self.boff[block_rows][pair] + ii
        cols = self.boff[self.col][pair] + jj
        diagonal = block_rows[pair] == self.col[pair]
        if not full:
            keep = ~diagonal | (ii <= jj)
            return rows[keep], cols[keep], idx[keep]
        mirror = ~diagonal
        return (np.concatenate([rows, cols[mirror]]), np.concatenate([cols, rows[mirror]]),
                np.concatenate([idx, idx[mirror]]))

    def sparse_matrix(self, full: bool, fmt: str = "csc") -> tuple[sp.spmatrix, np.ndarray]:
        """An empty-valued sparse S with this pattern and the storage indices that fill its ``data``."""
        rows, cols, idx = self.scalar_pattern(full)
        mat = sp.coo_matrix((np.arange(1, rows.size + 1, dtype=np.float64), (rows, cols)),
                            shape=(self.n, self.n)).asformat(fmt)
        mat.sort_indices()
        perm = idx[mat.data.astype(np.int64) - 1]
        return mat, perm


@dataclass
class ReducedSystem:
    """S (block storage), rhs and camera gradient of one trial, plus what back-substitution needs."""

    structure: SchurStructure
    data: np.ndarray
    rhs: np.ndarray
    gradient_cameras: np.ndarray
    q: np.ndarray  # (M, 2, 3): Q_e = Jp_e·L⁻ᵀ per observation, in the points' order (see eliminate_and_reduce)
    z: np.ndarray
    linv: np.ndarray  # (P, 6): each point's L⁻¹, its lower triangle row by row

    def dense(self) -> np.ndarray:
        """S as a dense (n, n) array whose upper triangle is filled."""
        st = self.structure
        out = np.zeros((st.n, st.n))
        _kernels.scatter_dense_upper(st.row_ptr, st.col, st.slot, st.bsize, st.boff, self.data, out)
        return out


def assemble(structure: SchurStructure, jc, jp, r, camera_damping, point_damping) -> ReducedSystem | None:
    """Eliminate the points and build S + diag(camera_damping); None if a damped point block is singular."""
    st = structure
    num_points = st.pt_ptr.shape[0] - 1
    q = np.empty((jc.shape[0], 2, 3))
    z = np.empty((num_points, 3))
    linv = np.empty((num_points, 6))
    data = np.empty(st.storage_size)
    rhs = np.empty(st.n)
    gc = np.empty(st.n)
    if not _kernels.eliminate_and_reduce(jc, jp, r, st.pt_ptr, st.pt_obs, st.point_var, point_damping, q, z, linv,
                                         st.obs_pt, st.obs_pos, st.bo_ptr, st.bo_obs, st.bo_side, st.bsize, st.boff,
                                         st.row_ptr, st.col, st.slot, st.row_order, st.pair_ptr, st.pair_e,
                                         st.pair_f, st.pair_side, st.self_ptr, st.self_pos, st.self_side, data, rhs,
                                         gc):
        return None
    data[st.diag_index] += camera_damping
    return ReducedSystem(st, data, rhs, gc, q, z, linv)


def back_substitute(system: ReducedSystem, dc: np.ndarray, jc, jp, r) -> tuple[np.ndarray, float]:
    """Point steps (P, 3) for camera step dc (n,), and the cost 0.5·Σ‖r + J·δ‖² that the linearisation (jc, jp, r)
    predicts for the whole step."""
    st = system.structure
    dp = np.empty((st.pt_ptr.shape[0] - 1, 3))
    model_cost = _kernels.back_substitute(dc, system.q, system.z, system.linv, st.obs_blocks, st.pt_ptr, st.pt_obs,
                                          st.point_var, st.boff, st.bsize, dp, jc, jp, r, st.obs_pt)
    return dp, float(model_cost)
