"""Three shaded views of a mesh in one PNG, ray-cast offscreen (Open3D's ``RaycastingScene``) and laid out with
matplotlib's Agg canvas."""

from __future__ import annotations

import os

import numpy as np

from raybundle.scene.mesh import Mesh

__all__ = ["render_views", "shade"]


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) world_from_cam rotation of a camera at eye looking at target (x right, y down, z forward)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def shade(mesh: Mesh, eye, target, up, size: int = 400, fov_deg: float = 40.0) -> np.ndarray:
    """(size, size, 3) float image in [0, 1]: the mesh seen from eye towards target, Lambert-shaded by a light at
    the eye (two-sided), tinted by the vertex colours where the mesh has them; white background."""
    import open3d as o3d

    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    world_from_cam = _look_at(eye, target, up)
    f = 0.5 * size / np.tan(np.radians(fov_deg) / 2)
    u, v = np.meshgrid(np.arange(size) - (size - 1) / 2, np.arange(size) - (size - 1) / 2)
    dirs = np.stack([u.ravel() / f, v.ravel() / f, np.ones(u.size)], axis=1) @ world_from_cam.T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    image = np.ones((size * size, 3))
    if mesh.num_faces:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
        rays = np.hstack([np.broadcast_to(eye, dirs.shape), dirs]).astype(np.float32)
        out = scene.cast_rays(o3d.core.Tensor(rays))
        hit = np.isfinite(out["t_hit"].numpy())
        normals = out["primitive_normals"].numpy()[hit].astype(np.float64)
        lambert = np.abs(np.einsum("ij,ij->i", normals, dirs[hit]))
        base = np.full((int(hit.sum()), 3), 0.8)
        if mesh.colors is not None:
            face = out["primitive_ids"].numpy()[hit].astype(np.int64)
            base = 0.35 + 0.65 * mesh.colors[mesh.faces[face]].mean(axis=1) / 255.0
        image[hit] = np.clip(base * (0.2 + 0.8 * lambert)[:, None], 0, 1)
    return image.reshape(size, size, 3)


def render_views(
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    up=(0.0, 0.0, 1.0),
    size: int = 400,
    title: str = "",
    elevation_deg: float = 25.0,
) -> None:
    """Write a PNG with three shaded views of the mesh, 120° apart about the ``up`` axis through its centre, from
    ``elevation_deg`` above its equator, at a distance that frames its bounding sphere."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from raybundle.io.atomic import atomic_write

    up = np.asarray(up, dtype=np.float64)
    up /= np.linalg.norm(up)
    if mesh.num_vertices:
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    else:
        lo, hi = -np.ones(3), np.ones(3)
    centre, radius = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-9)
    side = np.cross(up, [1.0, 0.0, 0.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(up, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    other = np.cross(up, side)
    distance = radius / np.sin(np.radians(20.0)) * 1.05
    fig = Figure(figsize=(12, 4.3))
    FigureCanvasAgg(fig)
    el = np.radians(elevation_deg)
    for k in range(3):
        az = np.radians(120.0 * k)
        direction = np.cos(el) * (np.cos(az) * side + np.sin(az) * other) + np.sin(el) * up
        image = shade(mesh, centre + distance * direction, centre, up, size)
        ax = fig.add_subplot(1, 3, k + 1)
        ax.imshow(image)
        ax.set_axis_off()
        ax.set_title(f"azimuth {120 * k}°", fontsize=9)
    fig.suptitle(title or f"{mesh.num_vertices} vertices, {mesh.num_faces} faces", fontsize=10)
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
