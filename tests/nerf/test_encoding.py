"""raybundle.nerf.encoding: the hash encoding's gradients against finite differences (float64 gradcheck), its
numba kernels against the torch formulation, and the trilinear / one-to-one structure of its coarse levels."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from raybundle.nerf.encoding import HashEncoding, positional_encoding, spherical_harmonics  # noqa: E402


def test_hash_encoding_gradients_match_finite_differences():
    enc = HashEncoding(levels=3, features=2, log2_table_size=8, min_resolution=2, max_resolution=9, dtype=torch.float64)
    torch.nn.init.normal_(enc.table)
    x = torch.rand(6, 3, dtype=torch.float64) * 0.9 + 0.05
    table = enc.table.detach().clone().requires_grad_(True)

    def f_table(tab):
        enc.table.data = tab
        idx, w = enc.vertex_weights(x)
        return (torch.nn.functional.embedding(idx, tab) * w[..., None]).sum(2).flatten(1)

    assert torch.autograd.gradcheck(f_table, (table,), eps=1e-6, atol=1e-6)
    xg = x.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: enc(p, fused=False), (xg,), eps=1e-7, atol=1e-5)


def test_fused_kernels_match_the_torch_formulation():
    enc = HashEncoding(levels=6, features=2, log2_table_size=10, min_resolution=4, max_resolution=64)
    torch.nn.init.normal_(enc.table)
    x = torch.rand(3000, 3)
    a, b = enc(x, fused=True), enc(x, fused=False)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    g = torch.randn_like(a)
    ga = torch.autograd.grad((a * g).sum(), enc.table)[0]
    gb = torch.autograd.grad((b * g).sum(), enc.table)[0]
    torch.testing.assert_close(ga, gb, atol=1e-4, rtol=1e-4)


def test_coarse_levels_interpolate_a_linear_table_exactly():
    # Level 0 (resolution 4, 125 vertices) is indexed one to one: a table holding f(vertex) = a·vertex reproduces
    # the linear function a·x at any point (trilinear interpolation is exact on linear functions).
    enc = HashEncoding(levels=1, features=1, log2_table_size=8, min_resolution=4, max_resolution=4)
    assert bool(enc.dense[0])
    ijk = torch.stack(torch.meshgrid(*(torch.arange(5.0),) * 3, indexing="ij"), -1).reshape(-1, 3)
    rows = (ijk[:, 0] + 5 * (ijk[:, 1] + 5 * ijk[:, 2])).long()
    coeff = torch.tensor([0.3, -1.2, 2.0])
    with torch.no_grad():
        enc.table.zero_()
        enc.table[rows, 0] = (ijk / 4.0) @ coeff
    x = torch.rand(200, 3)
    torch.testing.assert_close(enc(x)[:, 0], x @ coeff, atol=1e-5, rtol=0)


def test_positional_encoding_and_spherical_harmonics():
    x = torch.tensor([[0.25, -0.5, 1.0]])
    pe = positional_encoding(x, 2)
    assert pe.shape == (1, 15)
    assert pe[0, 3].item() == pytest.approx(math.sin(math.pi * 0.25))
    assert pe[0, 9].item() == pytest.approx(math.cos(math.pi * 0.25))
    # Orthonormality of the real SH basis over the sphere (Monte Carlo, 16 functions for degree 4).
    d = torch.randn(200000, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    d = d / d.norm(dim=1, keepdim=True)
    sh = spherical_harmonics(d, 4)
    gram = 4 * math.pi * sh.T @ sh / len(d)
    torch.testing.assert_close(gram, torch.eye(16, dtype=torch.float64), atol=0.03, rtol=0)
