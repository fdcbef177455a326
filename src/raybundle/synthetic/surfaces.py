"""Seeded samples of known closed surfaces (a sphere, a box, a torus) with normals, noise, outliers, a ring of
cameras and the visibility of each sample, for the surface-reconstruction tests and benchmarks.

Each surface is given by its exact signed distance function (negative inside; Hart 1996, "Sphere tracing", and
Quílez's closed forms for the box and the torus), so the distance of any point to the true surface is exact.
Visibility is decided by sphere tracing the SDF from the sample towards each camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raybundle._validation import as_array
from raybundle.scene.visibility import PointVisibility

__all__ = ["SURFACES", "Box", "Sphere", "SurfaceSample", "Torus", "ring_camera_centers", "sample_surface"]


@dataclass(frozen=True)
class Sphere:
    """A sphere of ``radius`` about the origin."""

    radius: float = 1.0

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """points (N, 3) -> (N,) signed distance (negative inside)."""
        return np.linalg.norm(points, axis=1) - self.radius

    def area(self) -> float:
        return 4.0 * np.pi * self.radius**2

    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n uniform samples (n, 3) on the surface and their outward normals (n, 3)."""
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.radius * d, d


@dataclass(frozen=True)
class Box:
    """An axis-aligned box about the origin with half-extents ``half`` (3,)."""

    half: tuple[float, float, float] = (1.0, 0.7, 0.5)

    def sdf(self, points: np.ndarray) -> np.ndarray:
        q = np.abs(points) - np.asarray(self.half)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def area(self) -> float:
        a, b, c = self.half
        return 8.0 * (a * b + b * c + a * c)

    def volume(self) -> float:
        return 8.0 * float(np.prod(self.half))

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        h = np.asarray(self.half)
        face_area = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]])
        axis = rng.choice(3, size=n, p=face_area / face_area.sum())
        sign = rng.choice([-1.0, 1.0], size=n)
        points = rng.uniform(-1.0, 1.0, size=(n, 3)) * h
        points[np.arange(n), axis] = sign * h[axis]
        normals = np.zeros((n, 3))
        normals[np.arange(n), axis] = sign
        return points, normals


@dataclass(frozen=True)
class Torus:
    """A torus about the z axis: tube centre circle of radius ``major``, tube radius ``minor``."""

    major: float = 1.0
    minor: float = 0.35

    def sdf(self, points: np.ndarray) -> np.ndarray:
        q = np.column_stack([np.linalg.norm(points[:, :2], axis=1) - self.major, points[:, 2]])
        return np.linalg.norm(q, axis=1) - self.minor

    def area(self) -> float:
        return 4.0 * np.pi**2 * self.major * self.minor

    def volume(self) -> float:
        return 2.0 * np.pi**2 * self.major * self.minor**2

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        # Area density is proportional to (R + r cos θ): rejection sampling on θ makes the samples uniform.
        out_t, out_p = [], []
        count = 0
        while count < n:
            theta = rng.uniform(0, 2 * np.pi, 2 * n)
            keep = rng.uniform(0, 1, 2 * n) < (self.major + self.minor * np.cos(theta)) / (self.major + self.minor)
            out_t.append(theta[keep])
            out_p.append(rng.uniform(0, 2 * np.pi, int(keep.sum())))
            count += int(keep.sum())
        theta, phi = np.concatenate(out_t)[:n], np.concatenate(out_p)[:n]
        normals = np.column_stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)])
        centre = self.major * np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
        return centre + self.minor * normals, normals


SURFACES = {"sphere": Sphere, "box": Box, "torus": Torus}


def surface_normals(surface, points: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """(N, 3) unit outward normals of ``surface`` at points (N, 3): the SDF's gradient by central differences."""
    grad = np.column_stack([surface.sdf(points + eps * e) - surface.sdf(points - eps * e) for e in np.eye(3)])
    return grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-300)


def ring_camera_centers(num: int, radius: float, heights: tuple[float, ...] = (0.0,)) -> np.ndarray:
    """(num · len(heights), 3) camera centres on circles of ``radius`` about the z axis at the given heights."""
    angles = 2 * np.pi * (np.arange(num) + 0.5) / num
    ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])
    return np.vstack([np.column_stack([ring, np.full(num, h)]) for h in heights])


def _visible(surface, points: np.ndarray, centers: np.ndarray, start: float) -> np.ndarray:
    """Whether the segment from each point (N, 3) to its camera centre (N, 3) stays outside the surface, by sphere
    tracing from ``start`` along it (a surface sample itself lies on the surface)."""
    d = centers - points
    length = np.linalg.norm(d, axis=1)
    d = d / length[:, None]
    t = np.full(len(points), start)
    free = np.ones(len(points), dtype=bool)
    idx = np.arange(len(points))
    for _ in range(100):
        if not len(idx):
            break
        s = surface.sdf(points[idx] + t[idx, None] * d[idx])
        hit = s < 1e-4
        free[idx[hit]] = False
        t[idx] += np.maximum(s, 1e-4)
        idx = idx[~hit & (t[idx] < length[idx])]
    free[idx] = False  # undecided after the last step (grazing the surface): not counted as seen
    return free


@dataclass(eq=False)
class SurfaceSample:
    """Samples of a known surface.

    points (N, 3), normals (N, 3) unit (random for outliers), is_outlier (N,) bool, visibility: the cameras that
    see each point, camera_centers (M, 3); surface: the true surface (``sdf``, ``area``, ``volume``).
    """

    points: np.ndarray
    normals: np.ndarray
    is_outlier: np.ndarray
    visibility: PointVisibility
    camera_centers: np.ndarray
    surface: object = field(repr=False)


def sample_surface(
    name: str,
    n: int,
    *,
    noise: float = 0.0,
    outlier_fraction: float = 0.0,
    num_cameras: int = 12,
    camera_radius: float = 3.0,
    seed: int = 0,
) -> SurfaceSample:
    """Sample ``n`` surface points of the named surface (``SURFACES``), with Gaussian noise of standard deviation
    ``noise`` along each axis, plus round(outlier_fraction · n) outliers drawn uniformly in the box 1.5 times the
    surface's and at least 0.1 from it, each seen by two to four random cameras of those that see it unoccluded.

    Cameras: ``num_cameras`` on each of two rings of ``camera_radius`` at heights ±0.4 · radius. A surface sample is
    seen by every camera it faces (normal · direction > 0.1) whose line of sight the surface does not block; samples
    no camera sees are dropped, so fewer than n may be returned. Raises ValueError for an unknown name.
    """
    if name not in SURFACES:
        raise ValueError(f"unknown surface {name!r}; expected one of {sorted(SURFACES)}")
    rng = np.random.default_rng(seed)
    surface = SURFACES[name]()
    exact, normals = surface.sample(int(n), rng)
    centers = ring_camera_centers(num_cameras, camera_radius, (-0.4 * camera_radius, 0.4 * camera_radius))
    to_cam = centers[None] - exact[:, None]
    facing = np.einsum("ik,ijk->ij", normals, to_cam) > 0.1 * np.linalg.norm(to_cam, axis=2)
    pi, ci = np.nonzero(facing)
    seen = np.zeros(facing.shape, dtype=bool)
    seen[pi, ci] = _visible(surface, exact[pi], centers[ci], 1e-3)
    keep = seen.any(axis=1)
    exact, normals, seen = exact[keep], normals[keep], seen[keep]
    points = exact + noise * rng.normal(size=exact.shape)
    lists = [np.flatnonzero(row) for row in seen]
    m = round(outlier_fraction * len(exact))
    extent = 1.5 * np.max(np.abs(exact), axis=0)
    outliers = np.zeros((0, 3))
    while len(outliers) < m:
        cand = rng.uniform(-extent, extent, size=(4 * m + 4, 3))
        outliers = np.vstack([outliers, cand[surface.sdf(cand) > 0.1]])
    outliers = outliers[:m]
    pi, ci = np.divmod(np.arange(m * len(centers)), len(centers))
    outlier_seen = _visible(surface, outliers[pi], centers[ci], 0.0).reshape(m, len(centers))
    for i in range(m):
        ok = np.flatnonzero(outlier_seen[i])
        k = min(len(ok), int(rng.integers(2, 5)))
        lists.append(np.sort(rng.choice(ok, size=k, replace=False)) if k else np.zeros(0, np.int64))
    out_normals = rng.normal(size=(m, 3))
    out_normals /= np.linalg.norm(out_normals, axis=1, keepdims=True)
    return SurfaceSample(
        points=as_array("points", np.vstack([points, outliers]), (None, 3)),
        normals=np.vstack([normals, out_normals]),
        is_outlier=np.concatenate([np.zeros(len(points), bool), np.ones(m, bool)]),
        visibility=PointVisibility.from_lists(lists),
        camera_centers=centers,
        surface=surface,
    )
