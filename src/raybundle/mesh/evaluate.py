"""Scores of a mesh: samples on it, exact point-to-mesh distances, the symmetric Chamfer distance, normal
consistency, watertightness, and silhouettes ray-cast with a pinhole camera (Open3D's ``RaycastingScene``, an
Embree BVH, offscreen) for the comparison with photographs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.geometry.rigid import Rigid3
from raybundle.scene.mesh import Mesh

__all__ = [
    "ChamferDistance",
    "chamfer_distance",
    "is_watertight",
    "normal_consistency",
    "point_to_mesh_distance",
    "sample_points",
    "silhouette",
    "silhouette_iou",
]


def sample_points(mesh: Mesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n points (n, 3) uniform over the mesh's area, and the unit normal (n, 3) of the face each lies on."""
    if mesh.num_faces == 0:
        raise ValueError("the mesh has no faces to sample")
    rng = np.random.default_rng(seed)
    area = mesh.face_areas()
    face = rng.choice(mesh.num_faces, size=int(n), p=area / area.sum())
    u, v = rng.uniform(size=(2, int(n)))
    fold = u + v > 1
    u[fold], v[fold] = 1 - u[fold], 1 - v[fold]
    tri = mesh.vertices[mesh.faces[face]]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return points, mesh.face_normals()[face]


def _scene(mesh: Mesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    return scene


def point_to_mesh_distance(mesh: Mesh, points) -> np.ndarray:
    """(N,) the exact distance from each point (N, 3) to the nearest point of the mesh's triangles."""
    import open3d as o3d

    x = as_array("points", points, (None, 3))
    if mesh.num_faces == 0:
        return np.full(len(x), np.inf)
    d = _scene(mesh).compute_distance(o3d.core.Tensor(x.astype(np.float32)))
    return d.numpy().astype(np.float64)


@dataclass(frozen=True)
class ChamferDistance:
    """accuracy: mean distance from the mesh (area samples) to the nearest reference point; completeness: mean
    distance from the reference points to the mesh; chamfer: their mean; *_median: the medians."""

    accuracy: float
    completeness: float
    chamfer: float
    accuracy_median: float
    completeness_median: float


def chamfer_distance(mesh: Mesh, reference, num_samples: int = 100_000, seed: int = 0) -> ChamferDistance:
    """The symmetric Chamfer distance between the mesh and reference points (N, 3), in world units."""
    from scipy.spatial import cKDTree

    ref = as_array("reference", reference, (None, 3))
    if mesh.num_faces == 0:
        return ChamferDistance(np.inf, np.inf, np.inf, np.inf, np.inf)
    samples, _ = sample_points(mesh, num_samples, seed)
    acc, _ = cKDTree(ref).query(samples)
    comp = point_to_mesh_distance(mesh, ref)
    return ChamferDistance(
        float(acc.mean()),
        float(comp.mean()),
        float(0.5 * (acc.mean() + comp.mean())),
        float(np.median(acc)),
        float(np.median(comp)),
    )


def normal_consistency(mesh: Mesh, points, normals, num_samples: int = 50_000, seed: int = 0) -> float:
    """The mean cosine between the mesh's face normals (at area samples) and the unit normal of the nearest of
    the reference points (N, 3) with normals (N, 3): 1 for a perfect outward mesh, −1 for one turned inside out."""
    from scipy.spatial import cKDTree

    ref = as_array("points", points, (None, 3))
    ref_n = as_array("normals", normals, (len(ref), 3))
    ref_n = ref_n / np.linalg.norm(ref_n, axis=1, keepdims=True)
    samples, face_n = sample_points(mesh, num_samples, seed)
    _, nearest = cKDTree(ref).query(samples)
    return float(np.einsum("ij,ij->i", face_n, ref_n[nearest]).mean())


def is_watertight(mesh: Mesh) -> bool:
    """Whether every edge joins exactly two faces that traverse it in opposite directions (a closed, consistently
    oriented 2-manifold boundary, components allowed)."""
    if mesh.num_faces == 0:
        return False
    f = mesh.faces
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = directed[:, 0] * (mesh.num_vertices + 1) + directed[:, 1]
    reverse = directed[:, 1] * (mesh.num_vertices + 1) + directed[:, 0]
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts != 1):
        return False  # a directed edge used twice: inconsistent orientation or a non-manifold edge
    return bool(np.isin(reverse, uniq, assume_unique=False).all())


def silhouette(mesh: Mesh, K, cam_from_world: Rigid3, width: int, height: int) -> np.ndarray:
    """(height, width) bool: which pixels' rays hit the mesh, for a pinhole camera K (3, 3) with the pixel centre of
    the top-left pixel at (0, 0)."""
    import open3d as o3d

    K = as_array("K", K, (3, 3))
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    dirs_cam = np.linalg.solve(K, pix.T).T
    world_from_cam = cam_from_world.inverse()
    dirs = dirs_cam @ world_from_cam.rotation.T
    origin = np.broadcast_to(world_from_cam.translation, dirs.shape)
    if mesh.num_faces == 0:
        return np.zeros((height, width), dtype=bool)
    rays = o3d.core.Tensor(np.hstack([origin, dirs]).astype(np.float32))
    hit = _scene(mesh).cast_rays(rays)["t_hit"].numpy()
    return np.isfinite(hit).reshape(height, width)


def silhouette_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks of one shape (1 when both are empty)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"the masks differ in shape: {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
