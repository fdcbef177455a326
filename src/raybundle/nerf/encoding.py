"""Input encodings for the radiance fields: NeRF's positional encoding, spherical harmonics for view directions, and
Instant-NGP's multi-resolution hash encoding, in plain torch (so that it runs on the CPU).

Hash encoding (Müller et al. 2022, eq. 3-4): level l has a grid of resolution N_l = floor(N_min · b^l); a point's
feature at that level is the trilinear blend of the F-vectors stored at the 8 surrounding grid vertices. A coarse
level whose (N_l + 1)^3 vertices fit in the table is indexed one to one (no collisions); a finer one hashes the
vertex, (x·1 ⊕ y·2654435761 ⊕ z·805459861) mod T. All levels' vertices are looked up in one ``embedding`` call
(one gather forward, one scatter-add backward), which is what the CPU does fastest in torch.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["HashEncoding", "positional_encoding", "spherical_harmonics"]

_PRIMES = (1, 2654435761, 805459861)
# The 8 vertices of a cell, as (8, 3) offsets 0/1.
_CORNERS = torch.tensor([[(c >> k) & 1 for k in range(3)] for c in range(8)], dtype=torch.int64)


def positional_encoding(x: torch.Tensor, num_frequencies: int, include_input: bool = True) -> torch.Tensor:
    """NeRF's γ(x): (…, D) → (…, D·(2·num_frequencies + include_input)), sin and cos of 2^k·π·x."""
    freqs = (2.0 ** torch.arange(num_frequencies, dtype=x.dtype, device=x.device)) * math.pi
    xf = (x[..., None, :] * freqs[:, None]).flatten(-2)
    parts = [x] if include_input else []
    return torch.cat([*parts, torch.sin(xf), torch.cos(xf)], dim=-1)


def spherical_harmonics(d: torch.Tensor, degree: int = 4) -> torch.Tensor:
    """Real spherical harmonics of unit directions d (…, 3) up to ``degree`` (1..4): (…, degree²) features."""
    x, y, z = d.unbind(-1)
    out = [torch.full_like(x, 0.28209479177387814)]
    if degree > 1:
        out += [-0.48860251190291987 * y, 0.48860251190291987 * z, -0.48860251190291987 * x]
    if degree > 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [
            1.0925484305920792 * xy,
            -1.0925484305920792 * yz,
            0.94617469575755997 * zz - 0.31539156525251999,
            -1.0925484305920792 * xz,
            0.54627421529603959 * (xx - yy),
        ]
    if degree > 3:
        out += [
            0.59004358992664352 * y * (-3.0 * xx + yy),
            2.8906114426405538 * xy * z,
            0.45704579946446572 * y * (1.0 - 5.0 * zz),
            0.3731763325901154 * z * (5.0 * zz - 3.0),
            0.45704579946446572 * x * (1.0 - 5.0 * zz),
            1.4453057213202769 * z * (xx - yy),
            0.59004358992664352 * x * (-xx + 3.0 * yy),
        ]
    return torch.stack(out, dim=-1)


class HashEncoding(nn.Module):
    """Multi-resolution hash encoding of points x (N, 3) in [0, 1]^3 → features (N, levels · features).

    levels L, features F per level, log2_table_size log2(T), resolutions from ``min_resolution`` to
    ``max_resolution`` in a geometric series. The table (L·T, F) starts uniform in ±1e-4 (the paper's init).
    """

    def __init__(
        self,
        levels: int = 16,
        features: int = 2,
        log2_table_size: int = 19,
        min_resolution: int = 16,
        max_resolution: int = 2048,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.levels, self.features, self.table_size = int(levels), int(features), 2 ** int(log2_table_size)
        growth = math.exp((math.log(max_resolution) - math.log(min_resolution)) / max(levels - 1, 1))
        res = [math.floor(min_resolution * growth**lv) for lv in range(levels)]
        self.register_buffer("resolutions", torch.tensor(res, dtype=torch.int64), persistent=False)
        dense = [(r + 1) ** 3 <= self.table_size for r in res]
        self.register_buffer("dense", torch.tensor(dense), persistent=False)
        self.register_buffer("offsets", torch.arange(levels, dtype=torch.int64) * self.table_size, persistent=False)
        self.table = nn.Parameter(torch.empty(levels * self.table_size, features, dtype=dtype).uniform_(-1e-4, 1e-4))

    @property
    def output_dim(self) -> int:
        return self.levels * self.features

    def vertex_weights(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(table rows (N, L, 8) int64, trilinear weights (N, L, 8)) of points x (N, 3) in [0, 1]^3."""
        res = self.resolutions.to(x.dtype)
        pos = x[:, None, :] * res[None, :, None]  # (N, L, 3)
        base = pos.floor()
        frac = pos - base
        base = base.long()
        corners = _CORNERS.to(x.device)
        v = base[:, :, None, :] + corners[None, None]  # (N, L, 8, 3)
        stride = (self.resolutions + 1)[None, :, None]
        dense_idx = v[..., 0] + stride * (v[..., 1] + stride * v[..., 2])
        hashed = (v[..., 0] * _PRIMES[0]) ^ (v[..., 1] * _PRIMES[1]) ^ (v[..., 2] * _PRIMES[2])
        idx = torch.where(self.dense[None, :, None], dense_idx, hashed) % self.table_size + self.offsets[None, :, None]
        # weight of a corner: Π over axes of frac (offset 1) or 1 - frac (offset 0)
        f = torch.stack([1.0 - frac, frac], dim=-1)  # (N, L, 3, 2)
        w = f[..., 0, :][:, :, corners[:, 0]] * f[..., 1, :][:, :, corners[:, 1]] * f[..., 2, :][:, :, corners[:, 2]]
        return idx, w

    def forward(self, x: torch.Tensor, fused: bool | None = None) -> torch.Tensor:
        """Features (N, L·F) of x (N, 3) in [0, 1]^3. fused: the numba kernels (default on the CPU, float32),
        else torch ops (any device and dtype, differentiable in x as well)."""
        # The far face would index vertex N_l + 1; keep points inside so that every vertex exists.
        x = x.clamp(0.0, 1.0 - 1e-6)
        if fused is None:
            fused = x.device.type == "cpu" and x.dtype == torch.float32 and self.table.dtype == torch.float32
        if fused:
            return _FusedHash.apply(x, self.table, self)
        idx, w = self.vertex_weights(x)
        feats = torch.nn.functional.embedding(idx, self.table)  # (N, L, 8, F)
        return (feats * w[..., None].to(feats.dtype)).sum(dim=2).flatten(1)


class _FusedHash(torch.autograd.Function):
    """The numba hash encoding: gradients for the table only (the sample positions are not learnt)."""

    @staticmethod
    def forward(ctx, x, table, enc):
        from raybundle.nerf._kernels import hash_encode_forward

        x = x.detach().contiguous()
        out = torch.empty(x.shape[0], enc.levels * enc.features, dtype=table.dtype)
        hash_encode_forward(
            x.numpy(), table.detach().numpy(), enc.resolutions.numpy(), enc.dense.numpy(), enc.table_size, out.numpy()
        )
        ctx.save_for_backward(x)
        ctx.enc = enc
        return out

    @staticmethod
    def backward(ctx, grad_out):
        from raybundle.nerf._kernels import hash_encode_backward

        (x,) = ctx.saved_tensors
        enc = ctx.enc
        grad_table = torch.zeros_like(enc.table)
        hash_encode_backward(
            x.numpy(),
            grad_out.contiguous().numpy(),
            enc.resolutions.numpy(),
            enc.dense.numpy(),
            enc.table_size,
            grad_table.numpy(),
        )
        return None, grad_table, None
