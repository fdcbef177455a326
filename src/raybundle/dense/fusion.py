"""Fusion of depth maps into one coloured cloud with normals, as COLMAP's ``stereo_fusion`` does (after
Schönberger et al., ECCV 2016, section 4.3, simplified to one hop).

Images are visited in order; every pixel with a depth that no earlier point has taken starts a cluster. Its point
is projected into each other image, and that image's pixel joins the cluster when it is unused and consistent:
relative depth difference at most ``max_depth_error``, its own point reprojecting within ``max_reproj_error`` px
of the starting pixel, and its normal within ``max_normal_error_deg``. Clusters of at least ``min_num_pixels``
pixels become points (the mean position, normal and colour); the pixels they used are not used again. The
visibility of a point is the set of images whose pixels joined it.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from raybundle.dense._fusion_kernels import fuse_reference
from raybundle.dense.workspace import Workspace
from raybundle.errors import InputError
from raybundle.io.colmap import read_model
from raybundle.io.colmap_dense import read_array, write_fused_ply, write_visibility
from raybundle.io.images import read_image

__all__ = ["FusedCloud", "FusionOptions", "FusionSummary", "fuse"]

log = logging.getLogger(__name__)


@dataclass
class FusionOptions:
    """min_num_pixels: least pixels (images) per point; max_reproj_error (px); max_depth_error (relative);
    max_normal_error_deg; input_type: "geometric" or "photometric" maps (geometric falls back to photometric for
    an image that lacks them)."""

    min_num_pixels: int = 3
    max_reproj_error: float = 2.0
    max_depth_error: float = 0.01
    max_normal_error_deg: float = 10.0
    input_type: str = "geometric"

    def check(self) -> None:
        if self.min_num_pixels < 1:
            raise ValueError(f"min_num_pixels must be at least 1, got {self.min_num_pixels}")
        if not (self.max_reproj_error > 0 and self.max_depth_error > 0 and 0 < self.max_normal_error_deg <= 180):
            raise ValueError("max_reproj_error, max_depth_error must be positive, max_normal_error_deg in (0, 180]")
        if self.input_type not in ("geometric", "photometric"):
            raise ValueError(f"input_type must be 'geometric' or 'photometric', got {self.input_type!r}")


@dataclass
class FusedCloud:
    """points (N, 3), normals (N, 3) float64, colors (N, 3) uint8, visibility: per point the (K,) indices of the
    images (positions in ``image_names``: the workspace's registered images in id order, as COLMAP
    counts them) that see it."""

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    visibility: list[np.ndarray]
    image_names: list[str]


@dataclass
class FusionSummary:
    """cloud; num_points; seconds; paths written (ply, vis)."""

    cloud: FusedCloud
    num_points: int
    seconds: float
    ply_path: str
    vis_path: str


def fuse(workspace: Workspace | str | os.PathLike, options: FusionOptions | None = None) -> FusionSummary:
    """Fuse the workspace's depth maps and write ``fused.ply`` and ``fused.ply.vis``.

    The images are the workspace's registered images in id order (the indices of ``fused.ply.vis``); an image
    without a depth map is left out with a warning. InputError when no image has one.
    """
    options = options or FusionOptions()
    options.check()
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    t0 = time.perf_counter()
    rec = read_model(ws.sparse_dir)
    registered = rec.registered_image_ids()
    names, order = [], []
    depths, normals, colours, ks, rs, ts = [], [], [], [], [], []
    for iid in registered:
        img = rec.images[iid]
        kinds = [options.input_type] + (["photometric"] if options.input_type == "geometric" else [])
        path = next((ws.depth_map_path(img.name, k) for k in kinds if os.path.isfile(ws.depth_map_path(img.name, k))),
                    None)
        if path is None:
            log.warning("fusion: image %s has no depth map; left out", img.name)
            continue
        kind = "geometric" if path.endswith(".geometric.bin") else "photometric"
        depth = read_array(path)
        normal = read_array(ws.normal_map_path(img.name, kind))
        colour = read_image(ws.image_path(img.name), grayscale=False)
        if colour.shape[:2] != depth.shape or normal.shape != (*depth.shape, 3):
            raise InputError(path, f"depth map {depth.shape} does not match its image {colour.shape[:2]} or normal "
                                   f"map {normal.shape}")
        cam = rec.cameras[img.camera_id]
        p = cam.params
        fx, fy, cx, cy = (p[0], p[0], p[1], p[2]) if cam.model == "SIMPLE_PINHOLE" else p[:4]
        names.append(img.name)
        order.append(registered.index(iid))
        depths.append(depth)
        normals.append(normal)
        colours.append(colour)
        ks.append(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]))
        rs.append(img.cam_from_world.rotation)
        ts.append(img.cam_from_world.translation)
    if not names:
        raise InputError(ws.stereo_dir, "no depth maps to fuse: run patch_match first")
    hh = max(d.shape[0] for d in depths)
    ww = max(d.shape[1] for d in depths)
    n = len(names)
    d_all = np.zeros((n, hh, ww), np.float32)
    n_all = np.zeros((n, hh, ww, 3), np.float32)
    c_all = np.zeros((n, hh, ww, 3), np.uint8)
    for j in range(n):
        h, w = depths[j].shape
        d_all[j, :h, :w], n_all[j, :h, :w], c_all[j, :h, :w] = depths[j], normals[j], colours[j]
    sizes = np.array([d.shape for d in depths], dtype=np.int64)
    K = np.stack(ks)
    Kinv = np.stack([np.linalg.inv(k) for k in ks])
    R, T = np.stack(rs), np.stack(ts)
    used = np.zeros((n, hh, ww), dtype=np.bool_)
    fparams = np.array([options.max_depth_error, options.max_reproj_error,
                        math.cos(math.radians(options.max_normal_error_deg))])
    pts, nrm, col, vis = [], [], [], []
    buf_p = np.empty((hh * ww, 3))
    buf_n = np.empty((hh * ww, 3))
    buf_c = np.empty((hh * ww, 3))
    buf_v = np.zeros((hh * ww, n), dtype=np.bool_)
    for j in range(n):
        m = fuse_reference(j, d_all, n_all, c_all, K, Kinv, R, T, sizes, used, fparams, options.min_num_pixels, buf_p,
                           buf_n, buf_c, buf_v)
        pts.append(buf_p[:m].copy())
        nrm.append(buf_n[:m].copy())
        col.append(buf_c[:m].copy())
        vis.append(buf_v[:m].copy())
    points = np.vstack(pts)
    visible = np.vstack(vis)
    cloud = FusedCloud(points, np.vstack(nrm), np.clip(np.rint(np.vstack(col)), 0, 255).astype(np.uint8),
                       [np.asarray(order)[np.flatnonzero(row)] for row in visible],
                       [rec.images[i].name for i in registered])
    write_fused_ply(ws.fused_ply, cloud.points, cloud.normals, cloud.colors)
    write_visibility(ws.fused_vis, cloud.visibility)
    return FusionSummary(cloud, len(points), time.perf_counter() - t0, ws.fused_ply, ws.fused_vis)
