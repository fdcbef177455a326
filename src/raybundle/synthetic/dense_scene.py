"""A seeded multi-view stereo scene with exact depth: textured planes and a sphere, ray-cast in numpy.

The world's y axis points down (as ``look_at`` expects). A textured floor (y = 0) and a back wall carry a sphere
resting on the floor and a tilted panel; ``num_cameras`` cameras on an arc in front of them look at the sphere.
The surfaces are coloured by a 3-D value noise (three octaves of trilinearly interpolated random lattice values),
a function of the world point only, so every view sees the same texture and photo-consistency holds exactly.
One ray per pixel; the finest texture cell is about 4 px wide whatever the image size, so the texture does not
alias.

The result holds the PINHOLE model (cameras, poses and sparse points with their tracks: surface samples seen,
unoccluded, by at least two views), the RGB images, and per image the true depth (z in the camera frame, 0 where
the ray hits nothing) and normal (camera frame, facing the camera). ``distance_to_surface`` and ``sample_surface``
serve the accuracy and completeness of a fused cloud.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.scene.reconstruction import Reconstruction
from raybundle.synthetic.two_view import look_at

__all__ = ["DenseScene", "DenseSceneOptions", "make_dense_scene"]


@dataclass
class DenseSceneOptions:
    """width, height: image size (px); num_cameras: views on the arc (spanning ``arc_deg`` degrees) at distance
    ``radius`` from the sphere and height ``camera_height`` above the floor; focal: in pixels at 640 px wide
    (scaled with the width); num_points: surface samples tried for the sparse model; texture_scale: the finest
    texture cell (world units; None: 0.025 at 640 px wide, scaled inversely with the width); seed."""

    width: int = 640
    height: int = 480
    num_cameras: int = 12
    arc_deg: float = 80.0
    radius: float = 4.0
    camera_height: float = 1.6
    focal: float = 600.0
    num_points: int = 3000
    texture_scale: float | None = None
    seed: int = 0

    def check(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"image size must be at least 16x16, got {self.width}x{self.height}")
        if self.num_cameras < 2:
            raise ValueError(f"num_cameras must be at least 2, got {self.num_cameras}")
        if not (self.radius > 1.5 and self.focal > 0 and (self.texture_scale is None or self.texture_scale > 0)):
            raise ValueError("radius must exceed 1.5, focal and texture_scale must be positive")


@dataclass
class _Rectangle:
    origin: np.ndarray  # a corner (3,)
    u: np.ndarray  # edge vectors (3,), orthogonal
    v: np.ndarray


@dataclass
class DenseScene:
    """reconstruction: PINHOLE cameras, registered images named ``view_XX.png`` and sparse points; images: {image
    id: (H, W, 3) uint8}; depths: {image id: (H, W) float64}; normals: {image id: (H, W, 3) float64, camera
    frame}; sphere: (centre (3,), radius)."""

    reconstruction: Reconstruction
    images: dict[int, np.ndarray]
    depths: dict[int, np.ndarray]
    normals: dict[int, np.ndarray]
    sphere: tuple[np.ndarray, float]
    rectangles: list[_Rectangle] = field(repr=False, default_factory=list)

    def distance_to_surface(self, points) -> np.ndarray:
        """Distance (N,) from world points (N, 3) to the nearest surface of the scene."""
        x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        centre, r = self.sphere
        best = np.abs(np.linalg.norm(x - centre, axis=1) - r)
        for rect in self.rectangles:
            d = x - rect.origin
            a = np.clip(d @ rect.u / (rect.u @ rect.u), 0, 1)
            b = np.clip(d @ rect.v / (rect.v @ rect.v), 0, 1)
            nearest = rect.origin + a[:, None] * rect.u + b[:, None] * rect.v
            best = np.minimum(best, np.linalg.norm(x - nearest, axis=1))
        return best

    def covisible(self, image_id: int, min_views: int = 2, tolerance: float = 0.01) -> np.ndarray:
        """(H, W) bool: pixels of image ``image_id`` whose surface point at least ``min_views`` other images see
        unoccluded (their true depth there agrees within ``tolerance``, relative): the pixels multi-view stereo can
        reconstruct."""
        rec = self.reconstruction
        depth = self.depths[image_id]
        ys, xs = np.nonzero(depth > 0)
        world = _backproject(rec, image_id, xs, ys, depth[ys, xs])
        count = np.zeros(ys.size, dtype=np.int64)
        for iid in rec.registered_image_ids():
            if iid == image_id:
                continue
            img = rec.images[iid]
            cam = rec.cameras[img.camera_id]
            fx, fy, cx, cy = cam.params
            pc = img.cam_from_world.apply(world)
            z = np.where(pc[:, 2] > 0, pc[:, 2], np.nan)
            u = np.rint(fx * pc[:, 0] / z + cx)
            v = np.rint(fy * pc[:, 1] / z + cy)
            inside = np.isfinite(u) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
            ui, vi = np.where(inside, u, 0).astype(np.int64), np.where(inside, v, 0).astype(np.int64)
            true = self.depths[iid][vi, ui]
            count += inside & (np.abs(true - z) < tolerance * np.nan_to_num(z, nan=np.inf))
        out = np.zeros(depth.shape, dtype=bool)
        out[ys, xs] = count >= min_views
        return out

    def sample_surface(self, n: int, seed: int = 0, min_views: int = 1) -> np.ndarray:
        """Points (M, 3), M ≤ n: uniform samples of the surfaces that at least ``min_views`` images see (drawn
        from the pixels of the true depth maps; min_views > 1 uses ``covisible``)."""
        rng = np.random.default_rng(seed)
        rec = self.reconstruction
        ids = rec.registered_image_ids()
        per = int(np.ceil(n / len(ids)))
        out = []
        for iid in ids:
            depth = self.depths[iid]
            ys, xs = np.nonzero(self.covisible(iid, min_views - 1) if min_views > 1 else depth > 0)
            pick = rng.choice(ys.size, size=min(per, ys.size), replace=False)
            out.append(_backproject(rec, iid, xs[pick], ys[pick], depth[ys[pick], xs[pick]]))
        return np.vstack(out)[:n]


def _backproject(rec: Reconstruction, iid: int, xs, ys, depth) -> np.ndarray:
    img = rec.images[iid]
    fx, fy, cx, cy = rec.cameras[img.camera_id].params
    cam = np.column_stack([(xs - cx) / fx * depth, (ys - cy) / fy * depth, depth])
    return img.cam_from_world.inverse().apply(cam)


def _value_noise(x: np.ndarray, lattice: np.ndarray, scale: float) -> np.ndarray:
    """Trilinearly interpolated lattice values at points (N, 3) / scale, the lattice wrapping around."""
    n = lattice.shape[0]
    g = x / scale
    i0 = np.floor(g).astype(np.int64)
    f = g - i0
    f = f * f * (3 - 2 * f)  # smoothstep: no creases at the cell borders
    out = np.zeros(x.shape[0])
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                     * (f[:, 2] if dz else 1 - f[:, 2]))
                out += w * lattice[(i0[:, 0] + dx) % n, (i0[:, 1] + dy) % n, (i0[:, 2] + dz) % n]
    return out


def _cast(origins: np.ndarray, dirs: np.ndarray, sphere, rects) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance t (N,) along unit rays (inf: none) and the world normal (N, 3) there."""
    n = dirs.shape[0]
    t_best = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    centre, r = sphere
    oc = origins - centre
    b = np.sum(oc * dirs, axis=1)
    disc = b * b - (np.sum(oc * oc, axis=1) - r * r)
    hit = disc > 0
    t = np.where(hit, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t = np.where(t > 1e-9, t, np.inf)
    better = t < t_best
    t_best[better] = t[better]
    p = origins[better] + t[better, None] * dirs[better]
    normal[better] = (p - centre) / r
    for rect in rects:
        nrm = np.cross(rect.u, rect.v)
        nrm /= np.linalg.norm(nrm)
        denom = dirs @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((rect.origin - origins) @ nrm) / denom
        p = origins + t[:, None] * dirs
        d = p - rect.origin
        a = d @ rect.u / (rect.u @ rect.u)
        c = d @ rect.v / (rect.v @ rect.v)
        inside = (np.abs(denom) > 1e-12) & (t > 1e-9) & (a >= 0) & (a <= 1) & (c >= 0) & (c <= 1)
        better = inside & (t < t_best)
        t_best[better] = t[better]
        normal[better] = nrm
    return t_best, normal


def make_dense_scene(options: DenseSceneOptions | None = None, **overrides) -> DenseScene:
    """Render the scene (see the module docstring); overrides replace fields of ``options``."""
    import dataclasses

    options = dataclasses.replace(options or DenseSceneOptions(), **overrides)
    options.check()
    rng = np.random.default_rng(options.seed)
    lattices = [rng.random((64, 64, 64)) for _ in range(3)]
    tint = rng.uniform(0.6, 1.0, size=3)
    sphere = (np.array([0.0, -0.7, 0.0]), 0.7)
    rects = [
        _Rectangle(np.array([-2.5, 0.0, -2.0]), np.array([5.0, 0.0, 0.0]), np.array([0.0, 0.0, 4.0])),  # floor
        _Rectangle(np.array([-2.5, 0.0, -1.6]), np.array([0.0, -2.5, 0.0]), np.array([5.0, 0.0, 0.0])),  # wall
        # A panel leaning on the wall, beside the sphere.
        _Rectangle(np.array([0.9, 0.0, -0.6]), np.array([0.9, 0.0, -0.4]), np.array([0.0, -1.3, -0.5])),
    ]
    w, h = options.width, options.height
    f = options.focal * w / 640.0
    camera = Camera("PINHOLE", [f, f, (w - 1) / 2.0, (h - 1) / 2.0], w, h)
    rec = Reconstruction()
    cid = rec.add_camera(camera)
    images, depths, normals = {}, {}, {}
    angles = np.radians(np.linspace(-options.arc_deg / 2, options.arc_deg / 2, options.num_cameras))
    target = sphere[0] + np.array([0.0, 0.2, -0.3])
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    cell = options.texture_scale or 0.025 * 640.0 / w
    for k, ang in enumerate(angles):
        centre = np.array([options.radius * np.sin(ang), -options.camera_height, options.radius * np.cos(ang)])
        R = look_at(centre, target)
        pose = Rigid3(R, -R @ centre)
        rays = np.column_stack([(xs.ravel() - camera.params[2]) / f, (ys.ravel() - camera.params[3]) / f,
                                np.ones(h * w)])
        dirs = rays @ R  # Rᵀ·ray for every row
        norm = np.linalg.norm(dirs, axis=1)
        dirs /= norm[:, None]
        t_centre, n_centre = _cast(np.broadcast_to(centre, dirs.shape), dirs, sphere, rects)
        z_per_t = 1.0 / norm
        hit = np.isfinite(t_centre)
        p = centre + t_centre[hit, None] * dirs[hit]
        value = sum(0.6 ** o * _value_noise(p, lattices[o], cell * 2 ** o) for o in range(3)) / 1.96
        shade = np.zeros(h * w)
        shade[hit] = 0.15 + 0.85 * value
        colour = shade[:, None] * tint[None, :]
        hit = np.isfinite(t_centre)
        depth = np.where(hit, t_centre * z_per_t, 0.0).reshape(h, w)
        n_cam = (n_centre @ R.T).reshape(h, w, 3)
        facing = np.sum(n_cam * np.dstack([(xs - camera.params[2]) / f, (ys - camera.params[3]) / f,
                                           np.ones((h, w))]), axis=2)
        n_cam[facing > 0] *= -1  # planes have two sides: report the one that faces the camera
        iid = rec.add_image(f"view_{k:02d}.png", cid, np.zeros((0, 2)), cam_from_world=pose)
        images[iid] = np.clip(np.rint(colour.reshape(h, w, 3) * 255), 0, 255).astype(np.uint8)
        depths[iid] = depth
        normals[iid] = n_cam * hit.reshape(h, w)[:, :, None]
    scene = DenseScene(rec, images, depths, normals, sphere, rects)
    _add_sparse_points(scene, options.num_points, rng)
    return scene


def _add_sparse_points(scene: DenseScene, n: int, rng: np.random.Generator) -> None:
    """Sparse points: surface samples that at least two views see unoccluded, with exact keypoints."""
    rec = scene.reconstruction
    ids = rec.registered_image_ids()
    samples = scene.sample_surface(n, seed=int(rng.integers(1 << 31)))
    seen = []
    for iid in ids:
        img = rec.images[iid]
        cam = rec.cameras[img.camera_id]
        fx, fy, cx, cy = cam.params
        pc = img.cam_from_world.apply(samples)
        z = pc[:, 2]
        u = fx * pc[:, 0] / z + cx
        v = fy * pc[:, 1] / z + cy
        ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
        inside = (z > 0) & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
        ok = np.zeros(len(samples), dtype=bool)
        true = scene.depths[iid][np.clip(vi, 0, cam.height - 1), np.clip(ui, 0, cam.width - 1)]
        ok[inside] = np.abs(true[inside] - z[inside]) < 0.01 * z[inside]
        seen.append((ok, np.column_stack([u, v])))
    mask = np.stack([s for s, _ in seen])
    keep = np.flatnonzero(mask.sum(axis=0) >= 2)
    keypoints = {iid: [] for iid in ids}
    tracks = []
    for p in keep.tolist():
        track = []
        for row, iid in enumerate(ids):
            if mask[row, p]:
                track.append((iid, len(keypoints[iid])))
                keypoints[iid].append(seen[row][1][p])
        tracks.append(track)
    for iid in ids:
        img = rec.images[iid]
        img.keypoints = np.array(keypoints[iid]).reshape(-1, 2)
        img.point3d_ids = np.full(len(keypoints[iid]), -1, dtype=np.int64)
    for p, track in zip(keep.tolist(), tracks, strict=True):
        rec.add_point(samples[p], track)
