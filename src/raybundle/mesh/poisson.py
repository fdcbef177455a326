"""Screened Poisson surface reconstruction (Kazhdan and Hoppe, ACM ToG 2013) through Open3D, which bundles
Kazhdan's PoissonRecon; with normal estimation oriented towards the cameras, density trimming, cropping to the
cloud's box and vertex colours from the nearest points.

Open3D is used (not pymeshlab) because one wheel brings Poisson, quadric decimation, smoothing, connected
components and an exact ray caster (``RaycastingScene``) for the evaluation, on Linux, macOS and Windows.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array, is_int, is_real
from raybundle.mesh._checks import check_cloud
from raybundle.mesh.postprocess import from_open3d, remove_small_components
from raybundle.mesh.result import SurfaceResult
from raybundle.scene.visibility import PointVisibility

__all__ = ["PoissonOptions", "estimate_normals", "poisson"]

log = logging.getLogger(__name__)


@dataclass
class PoissonOptions:
    """Options of ``poisson``.

    depth: the octree's maximum depth; the finest grid has at most 2^depth cells a side (default 9).
    point_weight: the screening weight α that pulls the surface to the points (default 4.0, PoissonRecon's).
    trim: the fraction of vertices with the lowest sample density removed, with their faces; 0 keeps a closed
        surface (default 0.0).
    crop_to_bbox: remove faces outside the cloud's bounding box grown by ``bbox_margin`` of its diagonal (True).
    bbox_margin: see crop_to_bbox (default 0.02).
    scale: the reconstruction cube's size over the cloud's bounding cube (default 1.1).
    normal_neighbors: neighbours used to estimate missing normals (default 30).
    min_component_fraction: remove components smaller than this fraction of the largest (default 0.0: keep all).
    threads: threads for PoissonRecon; −1 (default): all.
    """

    depth: int = 9
    point_weight: float = 4.0
    trim: float = 0.0
    crop_to_bbox: bool = True
    bbox_margin: float = 0.02
    scale: float = 1.1
    normal_neighbors: int = 30
    min_component_fraction: float = 0.0
    threads: int = -1

    def check(self) -> None:
        if not (is_int(self.depth) and 1 <= self.depth <= 16):
            raise ValueError(f"depth must be an integer in [1, 16], got {self.depth!r}")
        if not (is_real(self.point_weight) and np.isfinite(self.point_weight) and self.point_weight >= 0):
            raise ValueError(f"point_weight must be a non-negative number, got {self.point_weight!r}")
        if not (is_real(self.trim) and 0 <= self.trim < 1):
            raise ValueError(f"trim must lie in [0, 1), got {self.trim!r}")
        if not (is_real(self.bbox_margin) and self.bbox_margin >= 0):
            raise ValueError(f"bbox_margin must be non-negative, got {self.bbox_margin!r}")
        if not (is_real(self.scale) and self.scale >= 1):
            raise ValueError(f"scale must be at least 1, got {self.scale!r}")
        if not (is_int(self.normal_neighbors) and self.normal_neighbors >= 3):
            raise ValueError(f"normal_neighbors must be an integer of at least 3, got {self.normal_neighbors!r}")
        if not (is_real(self.min_component_fraction) and 0 <= self.min_component_fraction <= 1):
            raise ValueError(f"min_component_fraction must lie in [0, 1], got {self.min_component_fraction!r}")
        if not (is_int(self.threads) and (self.threads == -1 or self.threads >= 1)):
            raise ValueError(f"threads must be -1 or a positive integer, got {self.threads!r}")


def estimate_normals(points, neighbors: int = 30, cameras=None, visibility: PointVisibility | None = None):
    """Unit normals (N, 3) of points (N, 3) from the principal axes of their ``neighbors`` nearest points, each
    turned to face the cameras that see it (``visibility`` into ``cameras`` (M, 3) centres), or the nearest camera
    when there is no visibility. Without cameras the orientation is propagated over the neighbour graph (Hoppe et al.
    1992) and turned to point away from the centroid on average, which suits a closed object only.
    """
    import open3d as o3d

    x = as_array("points", points, (None, 3))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(neighbors)))
    normals = np.asarray(pcd.normals).copy()
    if cameras is not None:
        centers = as_array("cameras", cameras, (None, 3))
        if visibility is not None:
            if len(visibility) != len(x):
                raise ValueError(f"visibility lists {len(visibility)} points, the cloud has {len(x)}")
            rays = centers[visibility.image_indices] - x[visibility.point_of_entry()]
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            towards = np.column_stack([np.bincount(visibility.point_of_entry(), rays[:, i], len(x)) for i in range(3)])
            unseen = visibility.counts() == 0
        else:
            towards, unseen = np.zeros_like(x), np.ones(len(x), dtype=bool)
        if unseen.any():
            from scipy.spatial import cKDTree

            _, nearest = cKDTree(centers).query(x[unseen])
            towards[unseen] = centers[nearest] - x[unseen]
        flip = np.einsum("ij,ij->i", normals, towards) < 0
    else:
        log.info("normals oriented without cameras: by propagation, then away from the centroid")
        pcd.orient_normals_consistent_tangent_plane(int(neighbors))
        normals = np.asarray(pcd.normals).copy()
        flip = np.full(len(x), np.einsum("ij,ij->", normals, x - x.mean(axis=0)) < 0)
    normals[flip] *= -1.0
    return normals


def poisson(
    points,
    normals=None,
    colors=None,
    options: PoissonOptions | None = None,
    *,
    cameras=None,
    visibility: PointVisibility | None = None,
) -> SurfaceResult:
    """A screened Poisson surface of an oriented cloud.

    points (N, 3); normals (N, 3) outward, or None to estimate them (``estimate_normals``, turned towards
    ``cameras`` (M, 3) centres, through ``visibility`` where given); colors (N, 3) uint8 or None: each vertex takes
    the colour of its nearest point. Returns a SurfaceResult (mesh faces outwards). Raises ValueError for an empty
    cloud or bad shapes and DegenerateConfigurationError for fewer than 4 points or points in one plane.
    """
    import open3d as o3d
    from scipy.spatial import cKDTree

    options = options or PoissonOptions()
    options.check()
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    x, c = check_cloud(points, colors)
    if normals is None:
        n = estimate_normals(x, options.normal_neighbors, cameras, visibility)
    else:
        n = as_array("normals", normals, (len(x), 3))
        length = np.linalg.norm(n, axis=1, keepdims=True)
        if np.any(length == 0):
            raise ValueError(f"normals has {int((length == 0).sum())} zero vector(s); pass None to estimate them")
        n = n / length
    seconds["normals"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))
    pcd.normals = o3d.utility.Vector3dVector(n)
    o3d_mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd,
        depth=int(options.depth),
        scale=float(options.scale),
        n_threads=int(options.threads),
        point_weight=float(options.point_weight),
    )
    densities = np.asarray(densities)
    seconds["poisson"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    faces_raw = len(o3d_mesh.triangles)
    if options.trim > 0 and len(densities):
        o3d_mesh.remove_vertices_by_mask(densities < np.quantile(densities, options.trim))
    if options.crop_to_bbox:
        lo, hi = x.min(axis=0), x.max(axis=0)
        pad = options.bbox_margin * np.linalg.norm(hi - lo)
        o3d_mesh = o3d_mesh.crop(o3d.geometry.AxisAlignedBoundingBox(lo - pad, hi + pad))
    o3d_mesh.remove_unreferenced_vertices()
    mesh = from_open3d(o3d_mesh)
    if c is not None and mesh.num_vertices:
        _, nearest = cKDTree(x).query(mesh.vertices)
        mesh.colors = c[nearest]
    else:
        mesh.colors = None
    mesh = remove_small_components(mesh, options.min_component_fraction)
    seconds["trim"] = time.perf_counter() - t0
    stats = {
        "input_points": len(x),
        "normals_estimated": normals is None,
        "faces_before_trim": int(faces_raw),
        "faces": mesh.num_faces,
    }
    return SurfaceResult(mesh, "poisson", seconds, stats)
