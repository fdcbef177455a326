"""The three radiance fields, each a documented configuration with one ``render`` entry point.

- ``tiny``: RBE549's Tiny NeRF (the NeRF authors' tiny_nerf notebook): positional encoding of x with 6
  frequencies, an 8 × 256 MLP with a skip at layer 4, no view directions, 64 stratified samples per ray.
- ``nerf``: the original NeRF (Mildenhall et al. 2020): x with 10 frequencies, view directions with 4, 8 × 256
  with a skip, a coarse network on 64 stratified samples and a fine one on 64 + 128 hierarchical samples.
- ``grid`` (the default): Instant-NGP (Müller et al. 2022): a multi-resolution hash encoding, a one-hidden-layer
  density MLP, a two-layer colour MLP on spherical harmonics of the view direction, samples marched at a fixed
  step through an occupancy grid (empty cells are skipped).

Points are in the scene box [-1, 1]^3 (``raybundle.nerf.data``); rays are (origins (R, 3), unit dirs (R, 3)).
``render`` returns color (R, 3), opacity (R,), depth (R,) and ``samples`` (how many the field evaluated).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from raybundle.nerf.encoding import HashEncoding, positional_encoding, spherical_harmonics
from raybundle.nerf.render import OccupancyGrid, box_span, composite, march, sample_pdf, stratified

__all__ = ["METHODS", "FieldConfig", "GridField", "NerfField", "TinyField", "make_field", "nerf_density"]

METHODS = ("grid", "nerf", "tiny")


@dataclass
class FieldConfig:
    """Every model's knobs (each method reads its own). ``for_method`` gives the documented defaults.

    grid: levels, features, log2_table_size, min/max_resolution, hidden (MLP width), geo_features, sh_degree,
    grid_resolution (occupancy), steps_per_diagonal (marching step = 2√3 / this), occupancy_threshold.
    tiny / nerf: depth, width, skip, pos_frequencies, dir_frequencies (0: no view directions), coarse_samples,
    fine_samples (0: no fine network).
    """

    method: str = "grid"
    levels: int = 8
    features: int = 2
    log2_table_size: int = 17
    min_resolution: int = 16
    max_resolution: int = 512
    hidden: int = 64
    geo_features: int = 15
    sh_degree: int = 4
    grid_resolution: int = 64
    steps_per_diagonal: int = 256
    occupancy_threshold: float = 0.01
    depth: int = 8
    width: int = 256
    skip: int = 4
    pos_frequencies: int = 10
    dir_frequencies: int = 4
    coarse_samples: int = 64
    fine_samples: int = 128
    extra: dict = field(default_factory=dict)

    @classmethod
    def for_method(cls, method: str, image_size: int = 100) -> FieldConfig:
        """Defaults of ``method`` for images about ``image_size`` px across (the grid's finest resolution and
        marching step follow the pixel footprint)."""
        if method == "tiny":
            return cls(method="tiny", pos_frequencies=6, dir_frequencies=0, coarse_samples=64, fine_samples=0)
        if method == "nerf":
            return cls(method="nerf")
        if method == "grid":
            return cls(
                method="grid",
                max_resolution=int(min(4096, max(64, 4 * image_size))),
                steps_per_diagonal=int(min(1024, max(128, round(2.5 * image_size)))),
                grid_resolution=64 if image_size <= 200 else 128,
            )
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")

    def to_dict(self) -> dict:
        return asdict(self)


def trunc_exp(x: torch.Tensor) -> torch.Tensor:
    """exp with its input clamped at 15 (Instant-NGP's density activation without the overflow)."""
    return torch.exp(x.clamp(max=15.0))


class GridField(nn.Module):
    """Instant-NGP's field: hash encoding → density MLP (σ, geometry features) → colour MLP with SH(dir)."""

    def __init__(self, cfg: FieldConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoding = HashEncoding(
            cfg.levels, cfg.features, cfg.log2_table_size, cfg.min_resolution, cfg.max_resolution
        )
        self.density_net = nn.Sequential(
            nn.Linear(self.encoding.output_dim, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1 + cfg.geo_features)
        )
        # The colour MLP's first layer on [geometry, SH(dir)], split in two: the direction half is computed once per
        # ray and gathered to its samples (a ray has tens of samples, all with one direction).
        self.color_geo = nn.Linear(cfg.geo_features, cfg.hidden, bias=False)
        self.color_dir = nn.Linear(cfg.sh_degree**2, cfg.hidden)
        self.color_net = nn.Sequential(
            nn.ReLU(), nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 3)
        )
        self.occupancy = OccupancyGrid(cfg.grid_resolution, cfg.occupancy_threshold)
        self.step = 2.0 * math.sqrt(3.0) / cfg.steps_per_diagonal

    def _geometry(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.density_net(self.encoding((x + 1.0) * 0.5))
        return trunc_exp(h[:, 0] - 1.0), h[:, 1:]

    def density(self, x: torch.Tensor) -> torch.Tensor:
        return self._geometry(x)[0]

    def _shade(self, x: torch.Tensor, dirs: torch.Tensor, ray_idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sigma, geo = self._geometry(x)
        dir_part = self.color_dir(spherical_harmonics(dirs, self.cfg.sh_degree))
        rgb = torch.sigmoid(self.color_net(self.color_geo(geo) + dir_part[ray_idx]))
        return sigma, rgb

    def forward(self, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(σ (N,), rgb (N, 3)) at points x (N, 3) seen along unit directions d (N, 3)."""
        return self._shade(x, d, torch.arange(len(x), device=x.device))

    def update_occupancy(self, generator: torch.Generator) -> float:
        return self.occupancy.update(self.density, self.step, generator)

    def render(self, origins, dirs, background, train: bool = False, generator=None, near: float = 0.0):
        jitter = (torch.rand(len(origins), generator=generator) if train else torch.full((len(origins),), 0.5)).to(
            origins.device
        )
        ray_idx, t = march(origins, dirs, self.occupancy.mask, self.step, jitter, near)
        x = origins[ray_idx] + t[:, None] * dirs[ray_idx]
        sigma, rgb = self._shade(x, dirs, ray_idx)
        dt = torch.full_like(t, self.step)
        out = composite(sigma, rgb, dt, ray_idx, len(origins), background, t)
        out["samples"] = len(t)
        return out


def nerf_density(raw: torch.Tensor) -> torch.Tensor:
    """σ of the NeRF MLPs' raw output: softplus(raw − 1), as in mip-NeRF, rather than the original's ReLU. Deep
    ReLU features are nearly collinear at initialisation, so the last layer's output shares one sign over every
    sample; when it is negative a ReLU density is zero everywhere, no sample has weight, nothing gets a gradient
    and the field renders the background for ever (it did, with seed 0, for both ``tiny`` and ``nerf``)."""
    return torch.nn.functional.softplus(raw - 1.0)


class _MLP(nn.Module):
    """NeRF's MLP: ``depth`` layers of ``width`` with the encoded input concatenated again after layer ``skip``;
    σ from the trunk, colour from one more 128-wide layer fed the encoded view direction (when there is one)."""

    def __init__(self, in_dim: int, dir_dim: int, depth: int, width: int, skip: int) -> None:
        super().__init__()
        self.skip = skip
        layers = []
        for k in range(depth):
            d_in = in_dim if k == 0 else width + (in_dim if k == skip else 0)
            layers.append(nn.Linear(d_in, width))
        self.layers = nn.ModuleList(layers)
        self.sigma = nn.Linear(width, 1)
        self.feature = nn.Linear(width, width)
        self.rgb = nn.Sequential(nn.Linear(width + dir_dim, width // 2), nn.ReLU(), nn.Linear(width // 2, 3))

    def trunk(self, x_enc: torch.Tensor) -> torch.Tensor:
        """The ``depth`` layers' output (N, width) for encoded points (N, in_dim)."""
        h = x_enc
        for k, layer in enumerate(self.layers):
            if k == self.skip:
                h = torch.cat([h, x_enc], -1)
            h = torch.relu(layer(h))
        return h

    def forward(self, x_enc: torch.Tensor, d_enc: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(x_enc)
        sigma = nerf_density(self.sigma(h)[:, 0])
        f = self.feature(h)
        if d_enc is not None:
            f = torch.cat([f, d_enc], -1)
        return sigma, torch.sigmoid(self.rgb(f))


class NerfField(nn.Module):
    """The original NeRF: coarse + fine MLPs, stratified then hierarchical samples (``tiny``: coarse only)."""

    def __init__(self, cfg: FieldConfig) -> None:
        super().__init__()
        self.cfg = cfg
        in_dim = 3 * (2 * cfg.pos_frequencies + 1)
        dir_dim = 3 * (2 * cfg.dir_frequencies + 1) if cfg.dir_frequencies > 0 else 0
        self.coarse = _MLP(in_dim, dir_dim, cfg.depth, cfg.width, cfg.skip)
        self.fine = _MLP(in_dim, dir_dim, cfg.depth, cfg.width, cfg.skip) if cfg.fine_samples > 0 else None

    def _eval(self, net: _MLP, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d_enc = positional_encoding(d, self.cfg.dir_frequencies) if self.cfg.dir_frequencies > 0 else None
        return net(positional_encoding(x, self.cfg.pos_frequencies), d_enc)

    def density(self, x: torch.Tensor) -> torch.Tensor:
        net = self.fine if self.fine is not None else self.coarse
        return nerf_density(net.sigma(net.trunk(positional_encoding(x, self.cfg.pos_frequencies)))[:, 0])

    def _pass(self, net, origins, dirs, t, t1, background):
        """Render depths t (R, S) sorted; each sample's length runs to the next (the last to the box exit)."""
        r, s = t.shape
        dt = torch.cat([t[:, 1:] - t[:, :-1], (t1[:, None] - t[:, -1:]).clamp_min(0.0)], 1)
        x = (origins[:, None, :] + t[..., None] * dirs[:, None, :]).reshape(-1, 3)
        d = dirs[:, None, :].expand(r, s, 3).reshape(-1, 3)
        sigma, rgb = self._eval(net, x, d)
        ray_idx = torch.arange(r, device=t.device).repeat_interleave(s)
        return composite(sigma, rgb, dt.reshape(-1), ray_idx, r, background, t.reshape(-1))

    def render(self, origins, dirs, background, train: bool = False, generator=None, near: float = 0.0):
        t0, t1 = box_span(origins, dirs, near)
        t1 = torch.maximum(t1, t0)  # a ray that misses the box gets empty samples (zero length)
        t = stratified(t0, t1, self.cfg.coarse_samples, train, generator)
        out = self._pass(self.coarse, origins, dirs, t, t1, background)
        samples = t.numel()
        if self.fine is not None:
            w = out["weights"].reshape(t.shape)
            mids = 0.5 * (t[:, 1:] + t[:, :-1])
            bins = torch.cat([t0[:, None], mids, t1[:, None]], 1)
            t_fine = sample_pdf(bins, w, self.cfg.fine_samples, train, generator).detach()
            t_all, _ = torch.sort(torch.cat([t, t_fine], 1), 1)
            coarse = out
            out = self._pass(self.fine, origins, dirs, t_all, t1, background)
            out["coarse_color"] = coarse["color"]
            samples += t_all.numel()
        out["samples"] = samples
        return out

    def update_occupancy(self, generator: torch.Generator) -> float:
        return 1.0


class TinyField(NerfField):
    """Tiny NeRF: ``NerfField`` with the tiny configuration (no view directions, no fine network)."""


def make_field(cfg: FieldConfig) -> nn.Module:
    if cfg.method == "grid":
        return GridField(cfg)
    if cfg.method == "nerf":
        return NerfField(cfg)
    if cfg.method == "tiny":
        return TinyField(cfg)
    raise ValueError(f"unknown method {cfg.method!r}; choose one of {', '.join(METHODS)}")
