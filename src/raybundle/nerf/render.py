"""Volume rendering on packed samples, ray-box spans, stratified and hierarchical sampling, the occupancy grid.

Samples are *packed*: ray after ray, with ``ray_idx`` (S,) naming the ray of each sample, depth ``t`` (S,) and
length ``dt`` (S,). A sample of density σ over dt has opacity α = 1 − exp(−σ·dt) and is seen through the
transmittance T = exp(−Σ σ·dt of the samples before it on its ray) (Max 1995; NeRF eq. 3); a ray's colour is
Σ T·α·c plus (1 − Σ T·α) of the background.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["OccupancyGrid", "box_span", "composite", "march", "sample_pdf", "stratified"]


def box_span(origins: torch.Tensor, dirs: torch.Tensor, near: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Entry and exit depth (R,) of rays (R, 3), (R, 3) in the box [-1, 1]^3, entry >= near; exit <= entry for a
    ray that misses."""
    inv = 1.0 / torch.where(dirs.abs() < 1e-12, torch.full_like(dirs, 1e-12), dirs)
    a, b = (-1.0 - origins) * inv, (1.0 - origins) * inv
    t0 = torch.minimum(a, b).amax(dim=1).clamp_min(near)
    t1 = torch.maximum(a, b).amin(dim=1)
    return t0, t1


def composite(
    sigma: torch.Tensor,
    rgb: torch.Tensor,
    dt: torch.Tensor,
    ray_idx: torch.Tensor,
    num_rays: int,
    background: torch.Tensor,
    t: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Render packed samples: sigma (S,), rgb (S, 3), dt (S,), ray_idx (S,) sorted, ray after ray.

    Returns color (R, 3) over ``background`` (3,), opacity (R,), depth (R,) (expected t, 0 for empty rays; needs
    ``t``) and weights (S,). The running sum of σ·dt is taken in float64 over the whole batch and the sum before
    each ray's first sample subtracted, so that long batches lose no precision.
    """
    # Under autocast the MLPs hand back bfloat16: transmittance and the sums are taken in float32 at least.
    work = torch.promote_types(torch.promote_types(sigma.dtype, rgb.dtype), torch.float32)
    sigma, rgb = sigma.to(work), rgb.to(work)
    sd = sigma * dt
    cs = torch.cumsum(sd.double(), 0)
    before = cs - sd.double()  # exclusive sum up to each sample
    first = torch.zeros(num_rays, dtype=torch.int64, device=sigma.device)
    counts = torch.bincount(ray_idx, minlength=num_rays)
    first[1:] = torch.cumsum(counts, 0)[:-1]
    start = before[first.clamp_max(max(len(sd) - 1, 0))] if len(sd) else before.new_zeros(num_rays)
    trans = torch.exp(-(before - start[ray_idx])).to(sigma.dtype)
    weights = trans * (1.0 - torch.exp(-sd))
    color = torch.zeros(num_rays, 3, dtype=rgb.dtype, device=rgb.device).index_add(0, ray_idx, weights[:, None] * rgb)
    opacity = torch.zeros(num_rays, dtype=rgb.dtype, device=rgb.device).index_add(0, ray_idx, weights)
    out = {"color": color + (1.0 - opacity)[:, None] * background, "opacity": opacity, "weights": weights}
    if t is not None:
        out["depth"] = torch.zeros(num_rays, dtype=rgb.dtype, device=rgb.device).index_add(0, ray_idx, weights * t)
    return out


def stratified(
    t0: torch.Tensor, t1: torch.Tensor, samples: int, jitter: bool, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Depths (R, samples) in [t0, t1]: one per equal bin, at a uniform random place (jitter) or the bin centre."""
    u = torch.arange(samples, dtype=t0.dtype, device=t0.device)
    if jitter:
        u = u + torch.rand(len(t0), samples, generator=generator, dtype=t0.dtype, device=t0.device)
    else:
        u = u + 0.5
    span = (t1 - t0).clamp_min(0.0)
    return t0[:, None] + span[:, None] * (u / samples)


def sample_pdf(
    bins: torch.Tensor, weights: torch.Tensor, samples: int, jitter: bool, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Inverse-transform samples (R, samples) of the piecewise-constant pdf ``weights`` (R, B) over bin edges
    ``bins`` (R, B + 1): NeRF's hierarchical sampling (its sample_pdf)."""
    w = weights + 1e-5
    cdf = torch.cumsum(w / w.sum(-1, keepdim=True), -1)
    cdf = torch.cat([torch.zeros_like(cdf[:, :1]), cdf], -1)
    if jitter:
        u = torch.rand(len(bins), samples, generator=generator, dtype=bins.dtype, device=bins.device)
    else:
        u = torch.linspace(0.5 / samples, 1 - 0.5 / samples, samples, dtype=bins.dtype, device=bins.device).expand(
            len(bins), samples
        )
    idx = torch.searchsorted(cdf, u.contiguous(), right=True).clamp(1, cdf.shape[1] - 1)
    c0, c1 = cdf.gather(1, idx - 1), cdf.gather(1, idx)
    b0, b1 = bins.gather(1, idx - 1), bins.gather(1, idx)
    frac = (u - c0) / (c1 - c0).clamp_min(1e-8)
    return b0 + frac * (b1 - b0)


def march(
    origins: torch.Tensor,
    dirs: torch.Tensor,
    occupancy: np.ndarray,
    step: float,
    jitter: torch.Tensor,
    near: float = 0.0,
    max_samples: int = 1024,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Packed (ray_idx (S,), t (S,)) of rays (R, 3) in the box at t0 + (k + jitter) · step, in occupied cells of
    ``occupancy`` (G, G, G) bool only. jitter (R,) in [0, 1). On the CPU, through the numba kernel."""
    from raybundle.nerf._kernels import march_rays

    o = origins.detach().cpu().numpy().astype(np.float64)
    d = dirs.detach().cpu().numpy().astype(np.float64)
    j = jitter.detach().cpu().numpy().astype(np.float64)
    counts = np.zeros(len(o), np.int64)
    grid_res = occupancy.shape[0]
    march_rays(
        o,
        d,
        occupancy,
        grid_res,
        float(step),
        j,
        float(near),
        int(max_samples),
        counts,
        np.zeros(0, np.int64),
        np.zeros(0, np.float64),
    )
    total = int(counts.sum())
    ray_idx, t = np.empty(total, np.int64), np.empty(total, np.float64)
    if total:
        march_rays(o, d, occupancy, grid_res, float(step), j, float(near), int(max_samples), counts, ray_idx, t)
    return (
        torch.from_numpy(ray_idx).to(origins.device),
        torch.from_numpy(t).to(device=origins.device, dtype=origins.dtype),
    )


class OccupancyGrid:
    """Which cells of a (G, G, G) grid over [-1, 1]^3 may hold matter, from a running maximum of the density.

    Instant-NGP's rule: every ``update`` evaluates the density at one random point in each cell, keeps
    max(decay · old, new), and marks occupied the cells above min(threshold, mean) — the mean so that an
    untrained field does not empty the grid. Starts all occupied.
    """

    def __init__(self, resolution: int = 64, threshold: float = 0.01, decay: float = 0.95) -> None:
        self.resolution, self.threshold, self.decay = int(resolution), float(threshold), float(decay)
        self.density = np.full((resolution,) * 3, np.inf, np.float32)
        self.mask = np.ones((resolution,) * 3, bool)

    def cell_points(self, generator: torch.Generator, jitter: bool = True) -> torch.Tensor:
        """(G³, 3) points in [-1, 1]^3, one per cell (indexed [x, y, z], z fastest), random or at the centre."""
        g = self.resolution
        ijk = torch.stack(torch.meshgrid(*(torch.arange(g, dtype=torch.float32),) * 3, indexing="ij"), -1)
        ijk = ijk.reshape(-1, 3)
        off = torch.rand(ijk.shape, generator=generator) if jitter else torch.full(ijk.shape, 0.5)
        return (ijk + off) / g * 2.0 - 1.0

    def update(self, density_fn, step: float, generator: torch.Generator, chunk: int = 1 << 17) -> float:
        """Refresh from ``density_fn`` (points (N, 3) → σ (N,)); ``step``: the marching step, whose opacity
        1 − exp(−σ·step) the threshold is on. Returns the occupied fraction."""
        pts = self.cell_points(generator)
        with torch.no_grad():
            sigma = torch.cat([density_fn(pts[i : i + chunk]) for i in range(0, len(pts), chunk)])
        new = sigma.float().cpu().numpy().reshape(self.density.shape)
        old = np.where(np.isinf(self.density), 0.0, self.density)
        self.density = np.maximum(old * self.decay, new)
        sigma_min = -math.log(1.0 - self.threshold) / step
        self.mask = self.density > min(sigma_min, float(self.density.mean()))
        return float(self.mask.mean())

    def state_dict(self) -> dict:
        return {
            "density": torch.from_numpy(self.density.copy()),
            "mask": torch.from_numpy(self.mask.copy()),
            "resolution": self.resolution,
        }

    def load_state_dict(self, state: dict) -> None:
        self.density = state["density"].numpy().copy()
        self.resolution = int(state["resolution"])
        self.mask = state["mask"].numpy().copy()
