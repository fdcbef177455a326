"""Mesh clean-up through Open3D: quadric decimation (Garland and Heckbert 1997), Laplacian and Taubin smoothing
(Taubin 1995), and removal of small connected components."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import is_int, is_real
from raybundle.scene.mesh import Mesh

__all__ = [
    "SMOOTHERS",
    "PostprocessOptions",
    "decimate",
    "face_components",
    "from_open3d",
    "postprocess",
    "remove_small_components",
    "smooth",
    "to_open3d",
]


def to_open3d(mesh: Mesh):
    """An ``open3d.geometry.TriangleMesh`` of the mesh (colours as 0–1 floats)."""
    import open3d as o3d

    out = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces.astype(np.int32))
    )
    if mesh.colors is not None:
        out.vertex_colors = o3d.utility.Vector3dVector(mesh.colors / 255.0)
    if mesh.normals is not None:
        out.vertex_normals = o3d.utility.Vector3dVector(mesh.normals)
    return out


def from_open3d(o3d_mesh, keep_normals: bool = False) -> Mesh:
    """A Mesh of an Open3D triangle mesh (its vertex colours and, if asked, its vertex normals)."""
    colors = None
    if o3d_mesh.has_vertex_colors():
        colors = np.clip(np.round(np.asarray(o3d_mesh.vertex_colors) * 255.0), 0, 255).astype(np.uint8)
    normals = np.asarray(o3d_mesh.vertex_normals) if keep_normals and o3d_mesh.has_vertex_normals() else None
    return Mesh(
        np.asarray(o3d_mesh.vertices, dtype=np.float64).copy(),
        np.asarray(o3d_mesh.triangles, dtype=np.int64).copy(),
        colors,
        normals,
    )


def _drop_unused(mesh: Mesh, faces: np.ndarray) -> Mesh:
    used, inverse = np.unique(faces, return_inverse=True)
    return Mesh(
        mesh.vertices[used],
        inverse.reshape(-1, 3),
        None if mesh.colors is None else mesh.colors[used],
        None if mesh.normals is None else mesh.normals[used],
    )


def face_components(mesh: Mesh) -> np.ndarray:
    """(F,) the connected component of each face, faces joined where they share a vertex (scipy's
    ``connected_components`` on the face–vertex incidence graph; no Open3D import)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, v = mesh.num_faces, mesh.num_vertices
    rows = np.repeat(np.arange(n), 3)
    cols = n + mesh.faces.ravel()
    graph = coo_matrix((np.ones(3 * n, dtype=np.int8), (rows, cols)), shape=(n + v, n + v))
    _, labels = connected_components(graph, directed=False)
    return labels[:n]


def remove_small_components(mesh: Mesh, min_fraction: float = 0.1) -> Mesh:
    """The mesh without its connected components of fewer faces than ``min_fraction`` of the largest's."""
    if mesh.num_faces == 0 or min_fraction <= 0:
        return mesh
    labels = face_components(mesh)
    counts = np.bincount(labels)
    keep = counts[labels] >= min_fraction * counts.max()
    return mesh if keep.all() else _drop_unused(mesh, mesh.faces[keep])


def decimate(mesh: Mesh, target_faces: int) -> Mesh:
    """Quadric-error decimation to at most ``target_faces`` faces (vertex colours carried along)."""
    if not (is_int(target_faces) and target_faces > 0):
        raise ValueError(f"target_faces must be a positive integer, got {target_faces!r}")
    if mesh.num_faces <= target_faces:
        return mesh
    return from_open3d(to_open3d(mesh).simplify_quadric_decimation(int(target_faces)))


def _laplacian(m, iterations: int):
    return m.filter_smooth_laplacian(number_of_iterations=iterations)


def _taubin(m, iterations: int):
    return m.filter_smooth_taubin(number_of_iterations=iterations)


# Smoothing filters by name: Taubin's λ|μ pair does not shrink the surface; plain Laplacian does.
SMOOTHERS = {"laplacian": _laplacian, "taubin": _taubin}


def smooth(mesh: Mesh, method: str = "taubin", iterations: int = 10) -> Mesh:
    """The mesh smoothed by ``method`` (``SMOOTHERS``) for ``iterations`` rounds; faces and colours kept."""
    if method not in SMOOTHERS:
        raise ValueError(f"unknown smoothing {method!r}; expected one of {sorted(SMOOTHERS)}")
    if not (is_int(iterations) and iterations >= 0):
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    if iterations == 0 or mesh.num_faces == 0:
        return mesh
    out = from_open3d(SMOOTHERS[method](to_open3d(mesh), int(iterations)))
    return Mesh(out.vertices, mesh.faces, mesh.colors)


@dataclass
class PostprocessOptions:
    """What ``postprocess`` does, in this order.

    min_component_fraction: remove components smaller than this fraction of the largest (default 0.1; 0 keeps all).
    smoothing: None (default) or a name in ``SMOOTHERS``; smoothing_iterations: its rounds (default 10).
    target_faces: decimate to at most this many faces (None, default: keep all).
    """

    min_component_fraction: float = 0.1
    smoothing: str | None = None
    smoothing_iterations: int = 10
    target_faces: int | None = None

    def check(self) -> None:
        if not (is_real(self.min_component_fraction) and 0 <= self.min_component_fraction <= 1):
            raise ValueError(f"min_component_fraction must lie in [0, 1], got {self.min_component_fraction!r}")
        if self.smoothing is not None and self.smoothing not in SMOOTHERS:
            raise ValueError(f"unknown smoothing {self.smoothing!r}; expected None or one of {sorted(SMOOTHERS)}")
        if not (is_int(self.smoothing_iterations) and self.smoothing_iterations >= 0):
            raise ValueError(f"smoothing_iterations must be a non-negative integer, got {self.smoothing_iterations!r}")
        if self.target_faces is not None and not (is_int(self.target_faces) and self.target_faces > 0):
            raise ValueError(f"target_faces must be None or a positive integer, got {self.target_faces!r}")


def postprocess(mesh: Mesh, options: PostprocessOptions | None = None) -> Mesh:
    """Component removal, then smoothing, then decimation, as ``options`` ask."""
    options = options or PostprocessOptions()
    options.check()
    mesh = remove_small_components(mesh, options.min_component_fraction)
    if options.smoothing is not None:
        mesh = smooth(mesh, options.smoothing, options.smoothing_iterations)
    if options.target_faces is not None:
        mesh = decimate(mesh, options.target_faces)
    return mesh
