"""Fusion of depth maps into one coloured cloud with normals, as COLMAP's ``stereo_fusion`` does (after
Schönberger et al., ECCV 2016, section 4.3, simplified to one hop).

Images are visited in order; every pixel with a depth that no earlier point has taken starts a cluster. Its point
is projected into each other image, and that image's pixel joins the cluster when it is unused and consistent:
relative depth difference at most ``max_depth_error``, its own point reprojecting within ``max_reproj_error`` px
of the starting pixel, and its normal within ``max_normal_error_deg``. Clusters of at least ``min_num_pixels``
pixels become points (the mean position, normal and colour); the pixels they used are not used again. The
visibility of a point is the set of images whose pixels joined it.

A last pass drops the points that contradict what other images saw (free-space violations, as in Merrell et al.,
ICCV 2007, and OpenMVS's fusion): a point that lies clearly in front of the depth an image measured at its
projection, in an image that did not take part in it, sits in space that image saw through. Depth maps fatten
foreground edges by a pixel or two where the matching window straddles a depth discontinuity; those points
agree with neighbouring views, which fatten alike, but a view that sees the same place more frontally sees the
true surface behind them.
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

__all__ = ["FusedCloud", "FusionOptions", "FusionSummary", "free_space_violations", "fuse"]

log = logging.getLogger(__name__)


@dataclass
class FusionOptions:
    """min_num_pixels: least pixels (images) per point; max_reproj_error (px); max_depth_error (relative);
    max_normal_error_deg; input_type: "geometric" or "photometric" maps (geometric falls back to photometric for
    an image that lacks them).

    free_space_views: drop a point that lies in front of the measured depth in at least this many images that did
    not take part in it (0: keep every point; default 2, so that one image's outlier depth cannot remove a point);
    free_space_margin: in front means nearer than the measured depth by more than this fraction of it (0.005).
    """

    min_num_pixels: int = 3
    max_reproj_error: float = 2.0
    max_depth_error: float = 0.01
    max_normal_error_deg: float = 10.0
    input_type: str = "geometric"
    free_space_views: int = 2
    free_space_margin: float = 0.005

    def check(self) -> None:
        if self.min_num_pixels < 1:
            raise ValueError(f"min_num_pixels must be at least 1, got {self.min_num_pixels}")
        if not (self.max_reproj_error > 0 and self.max_depth_error > 0 and 0 < self.max_normal_error_deg <= 180):
            raise ValueError("max_reproj_error, max_depth_error must be positive, max_normal_error_deg in (0, 180]")
        if self.input_type not in ("geometric", "photometric"):
            raise ValueError(f"input_type must be 'geometric' or 'photometric', got {self.input_type!r}")
        if not (isinstance(self.free_space_views, int) and self.free_space_views >= 0):
            raise ValueError(f"free_space_views must be a non-negative integer, got {self.free_space_views!r}")
        if not (0 < self.free_space_margin < 1):
            raise ValueError(f"free_space_margin must lie in (0, 1), got {self.free_space_margin!r}")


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
    """cloud; num_points; seconds; paths written (ply, vis); free_space_dropped: points the free-space check
    removed (included in none of the counts above)."""

    cloud: FusedCloud
    num_points: int
    seconds: float
    ply_path: str
    vis_path: str
    free_space_dropped: int = 0


def free_space_violations(points, visible, depths, sizes, ks, rs, ts, margin: float) -> np.ndarray:
    """For each point, the number of images that saw through it: the point projects inside the image's depth map
    (pixel centres at integer coordinates, as the maps are sampled), the map has a depth there, and the point's
    depth is below d·(1 − margin), d being the least depth in the 3×3 pixels around. The least, because a point on
    an occluding edge may land on the background pixel beside it; its own surface is then one pixel away. Images
    that take part in the point (``visible``) do not count.

    points (N, 3) world; visible (N, V) bool; depths (V, H, W) float32 (0: none); sizes (V, 2) (height, width);
    ks, rs (V, 3, 3), ts (V, 3) cam_from_world. Returns (N,) int32.
    """
    from scipy.ndimage import minimum_filter

    count = np.zeros(len(points), np.int32)
    for j in range(len(depths)):
        nearest = minimum_filter(np.where(depths[j] > 0, depths[j], np.inf), size=3, mode="nearest")
        cam = points @ rs[j].T + ts[j]
        z = cam[:, 2]
        front = z > 0
        zs = np.where(front, z, 1.0)
        u = np.floor(ks[j, 0, 0] * cam[:, 0] / zs + ks[j, 0, 1] * cam[:, 1] / zs + ks[j, 0, 2] + 0.5)
        v = np.floor(ks[j, 1, 1] * cam[:, 1] / zs + ks[j, 1, 2] + 0.5)
        inside = front & (u >= 0) & (v >= 0) & (u < sizes[j, 1]) & (v < sizes[j, 0]) & ~visible[:, j]
        rows, cols = v[inside].astype(np.intp), u[inside].astype(np.intp)
        # The pixel itself must hold a depth (an empty one proves nothing); then its 3×3 least is the reference.
        # −inf where nothing was measured: no depth is nearer than it.
        measured = np.full(len(points), -np.inf)
        measured[inside] = np.where(depths[j, rows, cols] > 0, nearest[rows, cols], -np.inf)
        count += z < measured * (1.0 - margin)
    return count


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
    point_normals, point_colours = np.vstack(nrm), np.vstack(col)
    dropped = 0
    if options.free_space_views > 0 and len(points):
        keep = free_space_violations(points, visible, d_all, sizes, K, R, T, options.free_space_margin) \
            < options.free_space_views
        dropped = int(len(points) - keep.sum())
        log.info("fusion: %d of %d points lie in space that %d or more other images saw through; dropped",
                 dropped, len(points), options.free_space_views)
        points, visible, point_normals, point_colours = points[keep], visible[keep], point_normals[keep], \
            point_colours[keep]
    cloud = FusedCloud(points, point_normals, np.clip(np.rint(point_colours), 0, 255).astype(np.uint8),
                       [np.asarray(order)[np.flatnonzero(row)] for row in visible],
                       [rec.images[i].name for i in registered])
    write_fused_ply(ws.fused_ply, cloud.points, cloud.normals, cloud.colors)
    write_visibility(ws.fused_vis, cloud.visibility)
    return FusionSummary(cloud, len(points), time.perf_counter() - t0, ws.fused_ply, ws.fused_vis, dropped)
