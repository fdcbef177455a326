"""Surfaces from a Delaunay tetrahedralisation with visibility: Labatut, Pons and Keriven, "Efficient multi-view
reconstruction of large-scale scenes using interest points, Delaunay triangulation and graph cuts" (ICCV 2007), the
method behind COLMAP's ``delaunay_mesher``.

The points are merged on a grid (their visibility is the union of the merged points'), tetrahedralised together
with the corners of a box around them and the cameras (``scipy.spatial.Delaunay``), and every camera-to-point ray
carves free space: the faces it crosses gain a soft-visibility weight on the edge from the camera's side
(``_carving_kernels``), the tetrahedron holding the camera is tied to the source (outside), and the one just behind
the point to the sink (inside). A weight proportional to each face's area favours small surfaces where no ray
decides, and rejects the spikes that outliers pull out of the surface. The minimum s-t cut (PyMaxflow,
Boykov–Kolmogorov) labels each tetrahedron; the surface is the set of faces between inside and outside, oriented
outwards, with components much smaller than the largest removed.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array, is_real
from raybundle.errors import DegenerateConfigurationError
from raybundle.mesh._checks import check_cloud, check_spread
from raybundle.mesh.postprocess import remove_small_components
from raybundle.mesh.result import SurfaceResult
from raybundle.scene.mesh import Mesh
from raybundle.scene.visibility import PointVisibility

__all__ = ["DelaunayOptions", "delaunay", "merge_on_grid"]

log = logging.getLogger(__name__)

# Weight tying camera tetrahedra and those at the box corners to the outside: no cut may pass there.
_HARD = 1e12


@dataclass
class DelaunayOptions:
    """Options of ``delaunay``.

    voxel_size: edge of the merging grid's cells, world units; None (default): ``auto_voxel_factor`` times the
        median distance between neighbouring points.
    auto_voxel_factor: see voxel_size (default 1.0).
    sigma: the soft-visibility scale σ, world units; None (default): 2 × the voxel size.
    visibility_weight: the weight of one ray (default 1.0).
    sink_distance: how far behind its point, in units of σ, a ray ties its tetrahedron to the inside (default 0.5).
    smoothness: the weight of a face, as a fraction of the rays that cross a face of its size on a surface seen as
        often as the average point (area / spacing² · rays per point, spacing: the distance from its corners to
        their 4th nearest neighbours), added to the weights of the rays (default 0.5; 0.1 to 0.6 all keep the synthetic
        tests' bounds, and the temple's silhouettes improve up to 0.6).
    min_views: points seen by fewer images are dropped before merging (default 1).
    min_component_fraction: components with fewer faces than this fraction of the largest are removed (0.1).
    max_steps: the longest ray walk, in tetrahedra, before it is given up (default 100000).
    """

    voxel_size: float | None = None
    auto_voxel_factor: float = 1.0
    sigma: float | None = None
    visibility_weight: float = 1.0
    sink_distance: float = 0.5
    smoothness: float = 0.5
    min_views: int = 1
    min_component_fraction: float = 0.1
    max_steps: int = 100_000

    def check(self) -> None:
        for name in ("voxel_size", "sigma"):
            v = getattr(self, name)
            if v is not None and not (is_real(v) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be None or a positive number, got {v!r}")
        for name in ("auto_voxel_factor", "visibility_weight", "sink_distance"):
            v = getattr(self, name)
            if not (is_real(v) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (is_real(self.smoothness) and np.isfinite(self.smoothness) and self.smoothness >= 0):
            raise ValueError(f"smoothness must be a non-negative number, got {self.smoothness!r}")
        if not (is_real(self.min_component_fraction) and 0 <= self.min_component_fraction <= 1):
            raise ValueError(f"min_component_fraction must lie in [0, 1], got {self.min_component_fraction!r}")
        if int(self.min_views) < 1 or int(self.max_steps) < 1:
            raise ValueError("min_views and max_steps must be positive integers")


def median_spacing(points: np.ndarray, sample: int = 20000, seed: int = 0) -> float:
    """The median distance from a point (N, 3) to its nearest other point, over a seeded sample of at most
    ``sample`` points."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    query = points if len(points) <= sample else points[rng.choice(len(points), sample, replace=False)]
    d, _ = cKDTree(points).query(query, k=2)
    positive = d[:, 1][d[:, 1] > 0]
    return float(np.median(positive)) if len(positive) else 0.0


def merge_on_grid(
    points: np.ndarray, voxel: float, visibility: PointVisibility | None = None, colors: np.ndarray | None = None
):
    """Merge the points (N, 3) that share a cell of a grid of edge ``voxel``: their mean, mean colour and the
    union of their visibility. Returns (merged (P, 3), colors (P, 3) uint8 or None, visibility or None,
    cell of each input point (N,))."""
    keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    _, cell = np.unique(keys, axis=0, return_inverse=True)
    cell = cell.ravel()
    n = int(cell.max()) + 1
    count = np.bincount(cell, minlength=n).astype(np.float64)
    merged = np.column_stack([np.bincount(cell, points[:, i], n) for i in range(3)]) / count[:, None]
    mcolors = None
    if colors is not None:
        mcolors = np.round(
            np.column_stack([np.bincount(cell, colors[:, i].astype(np.float64), n) for i in range(3)]) / count[:, None]
        ).astype(np.uint8)
    mvis = None
    if visibility is not None:
        pairs = np.unique(np.column_stack([cell[visibility.point_of_entry()], visibility.image_indices]), axis=0)
        offsets = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 0], minlength=n))])
        mvis = PointVisibility(offsets, pairs[:, 1])
    return merged, mcolors, mvis, cell


def _check_visibility(visibility, n: int, cameras: np.ndarray) -> PointVisibility:
    if not isinstance(visibility, PointVisibility):
        raise TypeError(f"visibility must be a PointVisibility, got {type(visibility).__name__}")
    if len(visibility) != n:
        raise ValueError(f"visibility lists {len(visibility)} points, the cloud has {n}")
    if visibility.image_indices.size and visibility.image_indices.max() >= len(cameras):
        raise ValueError(
            f"visibility names image {int(visibility.image_indices.max())}, but there are {len(cameras)} cameras"
        )
    return visibility


def delaunay(
    points, visibility: PointVisibility, cameras, options: DelaunayOptions | None = None, colors=None
) -> SurfaceResult:
    """The surface of the cloud that its visibility rays carve out of a Delaunay tetrahedralisation.

    points (N, 3); visibility: the images (indices into ``cameras``) that see each point; cameras (M, 3): camera
    centres in world coordinates; colors (N, 3) uint8 or None, carried to the mesh's vertices.
    Returns a SurfaceResult whose mesh has outward faces (colours where given). Raises ValueError for an empty
    cloud, bad shapes or visibility that names no camera; DegenerateConfigurationError for fewer than 4 points or
    points in one plane (after merging).
    """
    options = options or DelaunayOptions()
    options.check()
    from scipy.spatial import Delaunay, QhullError

    from raybundle.mesh._carving_kernels import carve_rays, locate_points

    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    x, c = check_cloud(points, colors)
    centers = as_array("cameras", cameras, (None, 3))
    vis = _check_visibility(visibility, len(x), centers)
    seen = vis.counts() >= int(options.min_views)
    if not seen.all():
        keep = np.flatnonzero(seen)
        lists = [vis[i] for i in keep]
        x, c, vis = x[keep], (None if c is None else c[keep]), PointVisibility.from_lists(lists)
        if len(x) == 0:
            raise ValueError(
                f"no point is seen by {options.min_views} or more images: there are no rays to carve free space"
            )
    spacing = median_spacing(x)
    voxel = options.voxel_size or options.auto_voxel_factor * (spacing if spacing > 0 else 1e-3 * np.ptp(x))
    merged, mcolors, mvis, _ = merge_on_grid(x, voxel, vis, c)
    check_spread(merged)
    sigma = options.sigma or 2.0 * voxel
    seconds["merge"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # A box around the points and the cameras: every camera then lies inside the triangulation, and the tetrahedra
    # at its corners stand for the space outside.
    lo, hi = np.minimum(merged.min(0), centers.min(0)), np.maximum(merged.max(0), centers.max(0))
    pad = 0.1 * np.linalg.norm(hi - lo)
    corners = np.array(
        [
            [a, b, cz]
            for a in (lo[0] - pad, hi[0] + pad)
            for b in (lo[1] - pad, hi[1] + pad)
            for cz in (lo[2] - pad, hi[2] + pad)
        ]
    )
    vertices = np.ascontiguousarray(np.vstack([merged, corners]))
    try:
        tri = Delaunay(vertices)
    except QhullError as exc:
        raise DegenerateConfigurationError(f"the tetrahedralisation failed ({str(exc).splitlines()[0]})") from None
    simplices = np.ascontiguousarray(tri.simplices, dtype=np.int64)
    neighbors = np.ascontiguousarray(tri.neighbors, dtype=np.int64)
    num_cells = len(simplices)
    seconds["tetrahedralise"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    point_of_ray = mvis.point_of_entry()
    image_of_ray = mvis.image_indices
    # scipy's find_simplex first computes a barycentric transform for every tetrahedron, which costs more than
    # the whole carving; the kernel walks to the cameras instead.
    camera_cells = locate_points(vertices, simplices, neighbors, centers, int(options.max_steps))
    capacity = np.zeros((num_cells, 4))
    is_vertex = np.zeros(len(vertices), dtype=bool)
    is_vertex[simplices.ravel()] = True
    # Qhull may leave a point that lies on a face out of the triangulation; rays to it cannot end.
    usable = is_vertex[point_of_ray] & (camera_cells[image_of_ray] >= 0)
    point_of_ray, image_of_ray = point_of_ray[usable], image_of_ray[usable]
    origins = np.ascontiguousarray(centers[image_of_ray])
    behind = np.empty(len(origins), dtype=np.int64)
    failed = carve_rays(
        vertices,
        simplices,
        neighbors,
        origins,
        point_of_ray.astype(np.int64),
        camera_cells[image_of_ray],
        float(sigma),
        float(options.visibility_weight),
        float(options.sink_distance * sigma),
        int(options.max_steps),
        capacity,
        behind,
    )
    seconds["carve"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    source = np.zeros(num_cells)
    sink = np.zeros(num_cells)
    source[camera_cells[camera_cells >= 0]] = _HARD
    source[np.any(simplices >= len(merged), axis=1)] = _HARD
    np.add.at(sink, behind[behind >= 0], options.visibility_weight)

    # Each interior face once, as (cell i, its face k, neighbour j, j's face back to i).
    ci, ck = np.nonzero(neighbors >= 0)
    cj = neighbors[ci, ck]
    once = ci < cj
    ci, ck, cj = ci[once], ck[once], cj[once]
    back = np.argmax(neighbors[cj] == ci[:, None], axis=1)
    area = _face_areas(vertices, simplices, ci, ck)
    # About (views per point) · area / spacing² rays cross a face of the surface, with spacing the local distance
    # between points: the smoothness weight scales with that, so one value suits dense and sparse clouds and any σ.
    # The spacing is the smallest at the face's corners, so that a spike from an outlier to the surface, whose
    # base lies among close points, pays for its area.
    spacing = _local_spacing(merged, vertices)
    corner_spacing = spacing[_face_vertices(simplices, ci, ck)].min(axis=1)
    reg = options.smoothness * (len(origins) / max(len(merged), 1)) * area / corner_spacing**2
    import maxflow

    graph = maxflow.GraphFloat()
    nodes = graph.add_nodes(num_cells)
    graph.add_edges(ci, cj, capacity[ci, ck] + reg, capacity[cj, back] + reg)
    graph.add_grid_tedges(nodes, source, sink)
    flow = graph.maxflow()
    inside = graph.get_grid_segments(nodes)  # the sink's side
    seconds["graph_cut"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    mesh = _boundary_mesh(vertices, simplices, neighbors, inside, len(merged), mcolors)
    faces_before = mesh.num_faces
    mesh = remove_small_components(mesh, options.min_component_fraction)
    seconds["extract"] = time.perf_counter() - t0
    if failed:
        log.info("delaunay: %d of %d rays stopped before their point", failed, len(origins))
    stats = {
        "input_points": len(x),
        "merged_points": len(merged),
        "voxel_size": float(voxel),
        "sigma": float(sigma),
        "tetrahedra": int(num_cells),
        "rays": len(origins),
        "rays_stopped_early": int(failed),
        "inside_tetrahedra": int(inside.sum()),
        "flow": float(flow),
        "faces_before_cleanup": int(faces_before),
        "faces": mesh.num_faces,
    }
    return SurfaceResult(mesh, "delaunay", seconds, stats)


def _local_spacing(points: np.ndarray, vertices: np.ndarray, k: int = 4) -> np.ndarray:
    """(V,) for each point, the distance to its k-th nearest other point; the box corners after them get the box's
    size (their faces cost next to nothing)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(points).query(points, k=k + 1)
    spacing = np.maximum(d[:, -1], 1e-12)
    return np.concatenate([spacing, np.full(len(vertices) - len(points), np.ptp(vertices, axis=0).max())])


def _face_areas(vertices, simplices, cells, faces) -> np.ndarray:
    """Areas of face k (opposite vertex k) of each given cell."""
    tri = _face_vertices(simplices, cells, faces)
    a, b, c = vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _face_vertices(simplices, cells, faces) -> np.ndarray:
    """(K, 3) the vertices of face k of each cell, in the cyclic order (k+1, k+2, k+3)."""
    order = (faces[:, None] + np.arange(1, 4)[None]) % 4
    return simplices[cells[:, None], order]


def _boundary_mesh(vertices, simplices, neighbors, inside, num_points: int, colors) -> Mesh:
    """The faces between inside and outside tetrahedra (or the hull), oriented away from the inside one."""
    ci, ck = np.nonzero(inside[:, None] & ~np.where(neighbors >= 0, inside[np.maximum(neighbors, 0)], False))
    tri = _face_vertices(simplices, ci, ck)
    a, b, c = vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]]
    opposite = vertices[simplices[ci, ck]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), opposite - a) > 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    used, faces = np.unique(tri, return_inverse=True)
    faces = faces.reshape(-1, 3)
    if used.size and used.max() >= num_points:
        log.warning("delaunay: the surface touches the bounding box; the cloud may not be closed")
    vcolors = None
    if colors is not None:
        vcolors = np.vstack([colors, np.zeros((len(vertices) - num_points, 3), np.uint8)])[used]
    return Mesh(vertices[used], faces, vcolors)
