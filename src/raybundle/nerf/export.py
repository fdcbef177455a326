"""What a trained field gives back: videos along a camera path (imageio) and a coloured mesh of the density's level
set (scikit-image's marching cubes)."""

from __future__ import annotations

import math

import numpy as np
import torch

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3

__all__ = ["PATHS", "camera_path", "extract_mesh", "render_video"]

PATHS = ("orbit", "spiral", "train")


def _look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray) -> Rigid3:
    """cam_from_scene of a camera at ``center`` looking at ``target`` (+z forward, y down, x right)."""
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return Rigid3(R, -R @ center)


def camera_path(poses: list[Rigid3], kind: str, frames: int) -> list[Rigid3]:
    """``frames`` cam_from_scene poses: ``orbit`` (a circle at the training cameras' mean height and radius,
    around their mean up direction), ``spiral`` (the orbit rising and falling once), ``train`` (the training
    poses themselves, resampled to ``frames``)."""
    if kind == "train":
        idx = np.linspace(0, len(poses) - 1, frames).round().astype(int)
        return [poses[i] for i in idx]
    if kind not in PATHS:
        raise ValueError(f"unknown path {kind!r}; choose one of {', '.join(PATHS)}")
    centres = np.array([-p.rotation.T @ p.translation for p in poses])
    ups = np.array([-p.rotation[1] for p in poses])  # camera −y in scene coordinates
    up = ups.mean(axis=0)
    up /= np.linalg.norm(up)
    height = float(np.mean(centres @ up))
    radius = float(np.mean(np.linalg.norm(centres - np.outer(centres @ up, up), axis=1)))
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    out = []
    for k in range(frames):
        phi = 2.0 * math.pi * k / frames
        h = height * (1.0 + 0.5 * math.sin(phi)) if kind == "spiral" else height
        c = radius * (math.cos(phi) * a + math.sin(phi) * b) + h * up
        out.append(_look_at(c, np.zeros(3), up))
    return out


def _depth_image(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth (H, W) as a grey RGB image (H, W, 3) float in [0, 1], near bright."""
    d = np.clip((depth - near) / max(far - near, 1e-9), 0.0, 1.0)
    d = np.where(depth > 0, 1.0 - d, 0.0)
    return np.repeat(d[..., None], 3, axis=-1)


def render_video(
    field,
    camera: Camera,
    poses: list[Rigid3],
    path: str,
    background,
    device,
    what: str = "color",
    fps: int = 24,
    near: float = 0.0,
    far: float = 4.0,
    progress=None,
) -> int:
    """Render each pose and write ``path`` (.mp4 through imageio-ffmpeg, .gif through pillow). what: ``color``,
    ``depth`` or ``both`` (side by side). Returns the number of frames."""
    import imageio.v2 as imageio

    from raybundle.nerf.train import render_image

    frames = []
    for k, pose in enumerate(poses):
        rgb, depth = render_image(field, camera, pose, background, device)
        parts = {
            "color": [rgb],
            "depth": [_depth_image(depth, near, far)],
            "both": [rgb, _depth_image(depth, near, far)],
        }[what]
        frames.append((np.concatenate(parts, axis=1) * 255).round().astype(np.uint8))
        if progress is not None:
            progress(k + 1, len(poses))
    if path.lower().endswith(".gif"):
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    else:
        # macro_block_size 1: keep odd sizes (a 100 × 100 render) instead of resizing with a warning.
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
    return len(frames)


@torch.no_grad()
def extract_mesh(
    field, resolution: int = 128, level: float | None = None, device="cpu", chunk: int = 1 << 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) in scene coordinates, faces (F, 3), colours (V, 3) uint8) of the surface σ = level,
    by marching cubes (scikit-image) on a resolution³ grid over [-1, 1]^3. level: default the σ whose opacity
    over a grid cell is one half. Vertex colours are the field's colour seen from outside along the normal."""
    from skimage.measure import marching_cubes

    lin = torch.linspace(-1.0, 1.0, resolution)
    pts = torch.stack(torch.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    sigma = torch.cat([field.density(pts[i : i + chunk].to(device)).float().cpu() for i in range(0, len(pts), chunk)])
    vol = sigma.reshape(resolution, resolution, resolution).numpy()
    cell = 2.0 / (resolution - 1)
    if level is None:
        level = math.log(2.0) / cell
    if not (vol.min() < level < vol.max()):
        raise ValueError(
            f"the density never crosses {level:.3g} (range {vol.min():.3g} .. {vol.max():.3g}): "
            "nothing to mesh; train longer or pass another level"
        )
    verts, faces, normals, _ = marching_cubes(vol, level=level, spacing=(cell, cell, cell))
    verts = verts - 1.0
    # marching_cubes' normals point towards decreasing values, i.e. outwards from dense matter.
    n = torch.from_numpy(np.ascontiguousarray(normals)).float()
    n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-9)
    v = torch.from_numpy(np.ascontiguousarray(verts)).float()
    colors = []
    for i in range(0, len(v), chunk):
        _, rgb = field(v[i : i + chunk].to(device), -n[i : i + chunk].to(device))
        colors.append(rgb.float().cpu())
    rgb = (torch.cat(colors).numpy() * 255).round().clip(0, 255).astype(np.uint8)
    return verts.astype(np.float64), faces.astype(np.int64), rgb
