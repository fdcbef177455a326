"""raybundle.nerf.render: volume rendering against the analytic constant-density slab, ray-box spans, the
occupancy-grid marcher against a brute-force numpy march, and inverse-transform sampling."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from raybundle.nerf.render import box_span, composite, march, sample_pdf, stratified  # noqa: E402


@pytest.mark.parametrize("sigma", [0.3, 2.0, 15.0])
def test_constant_density_slab_matches_beer_lambert(sigma):
    # Rays along +z through a slab z in [0.2, 0.7] of density sigma and colour c, seen over background b:
    # colour = c (1 - exp(-sigma L)) + b exp(-sigma L), L = 0.5 / cos(angle); expected depth has a closed form.
    c, b = torch.tensor([0.9, 0.2, 0.4], dtype=torch.float64), torch.tensor([0.1, 0.5, 1.0], dtype=torch.float64)
    angles = torch.tensor([0.0, 0.3, 0.6], dtype=torch.float64)
    n = 4000
    t_list, idx_list = [], []
    for r, a in enumerate(angles):
        t0, t1 = 0.2 / torch.cos(a), 0.7 / torch.cos(a)
        t_list.append(t0 + (t1 - t0) * (torch.arange(n, dtype=torch.float64) + 0.5) / n)
        idx_list.append(torch.full((n,), r))
    t, ray_idx = torch.cat(t_list), torch.cat(idx_list)
    dt = torch.cat([torch.full((n,), float(0.5 / torch.cos(a) / n), dtype=torch.float64) for a in angles])
    out = composite(torch.full_like(t, sigma), c.expand(len(t), 3), dt, ray_idx, 3, b, t)
    L = 0.5 / torch.cos(angles)
    trans = torch.exp(-sigma * L)
    expect = c[None] * (1 - trans[:, None]) + b[None] * trans[:, None]
    torch.testing.assert_close(out["color"], expect, atol=1e-9, rtol=0)
    torch.testing.assert_close(out["opacity"], 1 - trans, atol=1e-9, rtol=0)
    t0 = 0.2 / torch.cos(angles)
    # E[t | hit] · P(hit) with an exponential distribution truncated at L.
    mean_depth = t0 * (1 - trans) + (1 - trans * (1 + sigma * L)) / sigma
    torch.testing.assert_close(out["depth"], mean_depth, atol=1e-6, rtol=1e-6)


def test_composite_handles_rays_without_samples():
    b = torch.tensor([0.2, 0.3, 0.4])
    out = composite(torch.tensor([1.0, 1.0]), torch.ones(2, 3), torch.tensor([0.5, 0.5]), torch.tensor([1, 1]), 3, b)
    torch.testing.assert_close(out["color"][0], b)
    torch.testing.assert_close(out["color"][2], b)
    assert out["opacity"][1] == pytest.approx(1 - np.exp(-1.0))


def test_box_span_and_stratified_samples():
    o = torch.tensor([[0.0, 0.0, -3.0], [0.0, 5.0, -3.0], [0.5, 0.0, 0.0]])
    d = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    t0, t1 = box_span(o, d)
    torch.testing.assert_close(t0[[0, 2]], torch.tensor([2.0, 0.0]))
    torch.testing.assert_close(t1[[0, 2]], torch.tensor([4.0, 0.5]))
    assert t1[1] <= t0[1]  # misses
    t = stratified(t0[:1], t1[:1], 8, jitter=True, generator=torch.Generator().manual_seed(0))
    bins = torch.floor((t - 2.0) / 0.25)
    torch.testing.assert_close(bins[0], torch.arange(8, dtype=torch.float32))


def _brute_march(o, d, occ, step, jitter):
    g = occ.shape[0]
    rays, ts = [], []
    for r in range(len(o)):
        with np.errstate(divide="ignore"):
            a, b = (-1 - o[r]) / d[r], (1 - o[r]) / d[r]
        t0, t1 = max(np.minimum(a, b).max(), 0.0), np.maximum(a, b).min()
        k = 0
        while t0 + (k + jitter[r]) * step < t1:
            t = t0 + (k + jitter[r]) * step
            cell = np.clip(((o[r] + t * d[r] + 1) * 0.5 * g).astype(int), 0, g - 1)
            if occ[tuple(cell)]:
                rays.append(r)
                ts.append(t)
            k += 1
    return np.array(rays), np.array(ts)


def test_march_keeps_exactly_the_samples_in_occupied_cells():
    rng = np.random.default_rng(1)
    occ = rng.random((8, 8, 8)) < 0.3
    o = rng.normal(0, 1, (50, 3))
    o = 3.0 * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = -o + rng.normal(0, 0.5, (50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    jitter = rng.random(50)
    ray_idx, t = march(torch.from_numpy(o), torch.from_numpy(d), occ, 0.05, torch.from_numpy(jitter))
    ref_idx, ref_t = _brute_march(o, d, occ, 0.05, jitter)
    assert len(ref_t) > 100
    np.testing.assert_array_equal(ray_idx.numpy(), ref_idx)
    np.testing.assert_allclose(t.numpy(), ref_t, atol=1e-9)


def test_sample_pdf_follows_the_weights():
    bins = torch.linspace(0, 1, 5).expand(1, 5).contiguous()
    w = torch.tensor([[0.0, 1.0, 0.0, 3.0]])
    s = sample_pdf(bins, w, 4000, jitter=True, generator=torch.Generator().manual_seed(0))
    frac_last = ((s >= 0.75) & (s <= 1.0)).float().mean().item()
    frac_second = ((s >= 0.25) & (s < 0.5)).float().mean().item()
    assert frac_last == pytest.approx(0.75, abs=0.03) and frac_second == pytest.approx(0.25, abs=0.03)
