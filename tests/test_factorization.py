"""Tests for raybundle.factorization: seeded orthographic / scaled-orthographic scenes with ground truth, missing
data, bad input, and the real CMU hotel sequence.

The shape is compared with the truth after an orthogonal Procrustes alignment (scipy, reflections allowed: the
depth reversal ambiguity of orthography), and the residual with the RMS a rank-3 fit leaves of pure noise.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from raybundle.factorization import Factorization, FactorizationOptions, factorize, factorize_missing

F, P = 20, 100


def scene(seed: int, noise: float = 0.0, scaled: bool = False, spread: float | None = None, frames: int = F,
          points: int = P):
    """W (2F, P) of points in a 200-px cube seen by orthographic cameras; rotations uniform (spread None) or
    within ``spread`` rad of the identity; scaled: per-frame scale in [0.8, 1.2] with frame 0 at 1."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-100, 100, (points, 3))
    rot = (Rotation.random(frames, random_state=seed) if spread is None
           else Rotation.from_rotvec(rng.uniform(-spread, spread, (frames, 3)))).as_matrix()
    scale = np.r_[1.0, rng.uniform(0.8, 1.2, frames - 1)] if scaled else np.ones(frames)
    t = rng.uniform(100, 400, (frames, 2))
    w = np.vstack([(scale[:, None] * rot[:, 0]) @ x.T + t[:, :1], (scale[:, None] * rot[:, 1]) @ x.T + t[:, 1:]])
    return w + rng.normal(0, noise, w.shape), x - x.mean(axis=0), rot, scale


def aligned_error(shape: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """RMS 3D distance after the best orthogonal alignment (reflection allowed), and that alignment's determinant."""
    q, _ = orthogonal_procrustes(shape, truth)
    return float(np.sqrt(np.mean(np.sum((shape @ q - truth) ** 2, axis=1)))), float(np.linalg.det(q))


def noise_rms(noise: float, frames: int = F, points: int = P) -> float:
    """Expected 2D residual RMS of a rank-3 fit of row-centred noise: σ·sqrt(dof / (F·P))."""
    dof = 2 * frames * (points - 1) - (3 * 2 * frames + 3 * (points - 1) - 9)
    return noise * np.sqrt(dof / (frames * points))


def random_mask(seed: int, missing: float, frames: int = F, points: int = P) -> np.ndarray:
    mask = np.random.default_rng(seed + 1000).random((frames, points)) >= missing
    mask[:2] = True  # every point seen in >= 2 frames
    return mask


def test_factorize_shapes():
    w, *_ = scene(0, noise=0.5, frames=7, points=30)
    res = factorize(w)
    assert isinstance(res, Factorization)
    assert res.rows_i.shape == res.rows_j.shape == (7, 3) and res.translation.shape == (7, 2)
    assert res.shape.shape == (30, 3) and res.singular_values.shape == (14,)
    assert res.reproject().shape == w.shape and res.scales.shape == (7,)
    assert (res.num_frames, res.num_points, res.iterations, res.converged) == (7, 30, 0, True)
    assert all(a.dtype == np.float64 for a in (res.rows_i, res.rows_j, res.translation, res.shape))


@pytest.mark.parametrize("scaled", [False, True])
@pytest.mark.parametrize("spread", [None, 0.5])
def test_factorize_noise_free_is_exact(scaled, spread):
    w, truth, rot, scale = scene(1, scaled=scaled, spread=spread)
    camera = "scaled_orthographic" if scaled else "orthographic"
    res = factorize(w, FactorizationOptions(camera=camera))
    err, _ = aligned_error(res.shape, truth)
    assert err < 1e-8 and res.residual_rms_px < 1e-9 and not res.used_pd_fallback
    np.testing.assert_allclose(res.scales, scale, atol=1e-9)
    np.testing.assert_allclose(np.sum(res.rows_i * res.rows_j, axis=1), 0, atol=1e-9)
    # Gauge: frame 0 looks along the world z axis; the shape centroid is the origin.
    np.testing.assert_allclose(np.vstack([res.rows_i[0], res.rows_j[0]]), np.eye(3)[:2], atol=1e-9)
    np.testing.assert_allclose(res.shape.mean(axis=0), 0, atol=1e-9)
    np.testing.assert_allclose(res.reproject(), w, atol=1e-8)
    # Relative rotations are recovered: frame f's axes seen from frame 0, up to the depth reversal of both.
    rel = rot[:, :2] @ rot[0].T  # (F, 2, 3) truth axes of frame f in frame-0 coordinates
    got = np.stack([res.rows_i, res.rows_j], axis=1) / scale[:, None, None]
    flip = np.diag([1.0, 1.0, -1.0])
    assert min(np.abs(got - rel).max(), np.abs(got @ flip - rel).max()) < 1e-8


@pytest.mark.parametrize("noise", [0.5, 1.0])
@pytest.mark.parametrize("camera", ["orthographic", "scaled_orthographic"])
def test_factorize_noise_bands(noise, camera):
    w, truth, _, scale = scene(2, noise=noise, scaled=camera == "scaled_orthographic")
    res = factorize(w, FactorizationOptions(camera=camera))
    # The residual is the noise that the rank-3 model cannot absorb (measured within 0.6% for these seeds).
    assert res.residual_rms_px == pytest.approx(noise_rms(noise), rel=0.03)
    err, _ = aligned_error(res.shape, truth)
    assert err < 0.8 * noise  # measured ≈ 0.5σ for points in a 200-px cube seen in 20 frames
    np.testing.assert_allclose(res.scales, scale, atol=0.01)


def test_factorize_residual_matches_numpy_svd():
    w, *_ = scene(3, noise=1.0, spread=0.4)
    centred = w - w.mean(axis=1, keepdims=True)
    u, s, vt = np.linalg.svd(centred)
    rank3 = (u[:, :3] * s[:3]) @ vt[:3]
    rms = np.sqrt(np.sum((centred - rank3) ** 2) / (F * P))
    res = factorize(w)
    assert res.residual_rms_px == pytest.approx(rms, rel=1e-10)
    np.testing.assert_allclose(res.singular_values, s, rtol=1e-10)


def test_factorize_reflection_is_an_exact_ambiguity():
    w, truth, *_ = scene(4)
    res = factorize(w)
    err, det = aligned_error(res.shape, truth)
    flip = np.diag([1.0, 1.0, -1.0])
    mirror = Factorization(res.rows_i @ flip, res.rows_j @ flip, res.translation, res.shape @ flip, 0.0,
                           res.singular_values, False)
    err_m, det_m = aligned_error(mirror.shape, truth)
    np.testing.assert_allclose(mirror.reproject(), res.reproject(), atol=1e-9)
    assert err < 1e-8 and err_m < 1e-8 and det * det_m < 0


def test_factorize_pd_fallback_on_small_noisy_rotations():
    # 4 frames within ~2° of each other and 2 px noise: the linear L = QQᵀ comes out indefinite (found by a scan
    # of seeds; 18 of 40 do this).
    rng = np.random.default_rng(1)
    x = rng.uniform(-50, 50, (20, 3))
    rot = Rotation.from_rotvec(rng.normal(0, 0.03, (4, 3))).as_matrix()
    w = np.vstack([rot[:, 0] @ x.T, rot[:, 1] @ x.T]) + rng.normal(0, 2, (8, 20))
    res = factorize(w)
    assert res.used_pd_fallback
    assert np.all(np.isfinite(res.shape)) and np.all(np.abs(res.scales - 1) < 0.05)
    centred = w - w.mean(axis=1, keepdims=True)
    s = np.linalg.svd(centred, compute_uv=False)
    assert res.residual_rms_px == pytest.approx(np.sqrt(np.sum(s[3:] ** 2) / 80), rel=1e-9)  # Q is invertible


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_factorize_missing_recovers_shape_with_30_percent_missing(noise):
    w, truth, *_ = scene(5, noise=noise, spread=0.6)
    mask = random_mask(5, 0.3)
    assert 0.25 < 1 - mask.mean() < 0.35
    res = factorize_missing(np.where(np.vstack([mask, mask]), w, np.nan), mask)
    assert res.converged and res.iterations < 100
    err, _ = aligned_error(res.shape, truth)
    if noise == 0:
        assert err < 1e-6 and res.residual_rms_px < 1e-6
    else:
        assert err < 0.9 * noise  # measured ≈ 0.66σ: fewer observations than complete data
        assert 0.8 * noise_rms(noise) < res.residual_rms_px < 1.02 * noise_rms(noise)


def test_factorize_missing_shapes_and_mask_layouts():
    w, *_ = scene(6, noise=0.3, frames=6, points=25)
    mask = random_mask(6, 0.2, frames=6, points=25)
    a = factorize_missing(w, mask)
    b = factorize_missing(w, np.vstack([mask, mask]))
    assert a.shape.shape == (25, 3) and a.rows_i.shape == (6, 3) and a.translation.shape == (6, 2)
    assert a.singular_values.shape == (12,)
    np.testing.assert_allclose(a.shape, b.shape)


def test_factorize_missing_with_full_mask_matches_factorize():
    w, *_ = scene(7, noise=1.0)
    full, als = factorize(w), factorize_missing(w, np.ones((F, P), bool))
    assert als.residual_rms_px == pytest.approx(full.residual_rms_px, rel=1e-6)
    assert aligned_error(als.shape, full.shape)[0] < 1e-3


def test_factorize_bad_input():
    w, *_ = scene(8, frames=5, points=10)
    with pytest.raises(ValueError, match="factorize_missing"):
        factorize(np.where(np.arange(w.size).reshape(w.shape) == 7, np.nan, w))
    with pytest.raises(ValueError, match="odd row count"):
        factorize(w[:-1])
    with pytest.raises(ValueError, match="shape"):
        factorize(w.ravel())
    with pytest.raises(ValueError, match="at least 3 frames and 4 points"):
        factorize(w[[0, 1, 5, 6]])
    with pytest.raises(ValueError, match="at least 3 frames and 4 points"):
        factorize(w[:, :3])
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-1, 1, (10, 2)), np.zeros(10)])
    rot = Rotation.random(5, random_state=0).as_matrix()
    planar = np.vstack([rot[:, 0] @ x.T, rot[:, 1] @ x.T])
    with pytest.raises(ValueError, match="rank-deficient"):
        factorize(planar)
    with pytest.raises(ValueError, match="rank-deficient"):
        factorize(np.vstack([np.tile(w[0], (5, 1)), np.tile(w[5], (5, 1))]))  # the same view in every frame
    for bad in (FactorizationOptions(camera="perspective"), FactorizationOptions(rank_tolerance=0),
                FactorizationOptions(pd_floor=2), FactorizationOptions(max_num_iterations=0),
                FactorizationOptions(function_tolerance=-1)):
        with pytest.raises(ValueError):
            factorize(w, bad)


def test_factorize_missing_bad_input():
    w, *_ = scene(9, frames=5, points=10)
    mask = np.ones((5, 10), bool)
    with pytest.raises(ValueError, match="mask must have shape"):
        factorize_missing(w, mask[:4])
    with pytest.raises(ValueError, match="boolean"):
        factorize_missing(w, mask.astype(int))
    uv = np.vstack([mask, mask])
    uv[0, 0] = False
    with pytest.raises(ValueError, match="u and v"):
        factorize_missing(w, uv)
    once = mask.copy()
    once[1:, 3] = False
    with pytest.raises(ValueError, match="point 3 is seen in fewer than 2 frames"):
        factorize_missing(w, once)
    few = mask.copy()
    few[2, :7] = False
    with pytest.raises(ValueError, match="frame 2 sees fewer than 4 points"):
        factorize_missing(w, few)
    nan_seen = w.copy()
    nan_seen[0, 0] = np.nan
    with pytest.raises(ValueError, match="observed entry"):
        factorize_missing(nan_seen, mask)


@pytest.fixture(scope="module")
def hotel_w(test_data):
    mat = scipy.io.loadmat(test_data / "cmu_hotel_tracked_points" / "point_trajectory.mat")
    return np.vstack([mat["Xs"], mat["Ys"]])


def tomasi_kanade(w: np.ndarray):
    """The reference, written out with numpy alone: register each row on its mean, truncate the SVD to rank 3
    (all of Σ into the motion, unlike the code's even split), solve the orthographic constraints |i_f|² = |j_f|² = 1,
    i_f·j_f = 0 on the 9 entries of L = QQᵀ through the duplication matrix of symmetric 3 × 3 matrices, and take
    Q = V·√Λ from L's eigendecomposition (not a Cholesky factor). Returns motion (2F, 3), shape (P, 3),
    translation (2F,), singular values and L's eigenvalues; the result equals the code's up to a rotation."""
    f = w.shape[0] // 2
    t = w.mean(axis=1)
    u, sv, vt = np.linalg.svd(w - t[:, None], full_matrices=False)
    m_hat, s_hat = u[:, :3] * sv[:3], vt[:3]
    dup = np.zeros((9, 6))  # vec(L) = dup @ (L00, L01, L02, L11, L12, L22)
    for k, (a, b) in enumerate([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]):
        dup[3 * a + b, k] = dup[3 * b + a, k] = 1.0
    i, j = m_hat[:f], m_hat[f:]
    rows = np.vstack([np.einsum("fa,fb->fab", x, y).reshape(f, 9) for x, y in ((i, i), (j, j), (i, j))]) @ dup
    vech = np.linalg.lstsq(rows, np.r_[np.ones(2 * f), np.zeros(f)], rcond=None)[0]
    ell = (dup @ vech).reshape(3, 3)
    lam, vec = np.linalg.eigh(ell)
    q = vec * np.sqrt(np.clip(lam, 0.0, None))
    return m_hat @ q, np.linalg.solve(q, s_hat).T, t, sv, lam


def test_hotel_rank3_fit(hotel_w):
    res = factorize(hotel_w)
    motion, shape, t, sv, lam = tomasi_kanade(hotel_w)
    f, p = 51, 491
    assert np.all(lam > 0)  # L is positive definite: no fallback in the reference either
    assert not res.used_pd_fallback
    # The residual is what the rank-3 truncation drops: the reference's model against the input W, and its
    # singular values. A few bad tracks dominate it (one is off by up to 116 px; without the 10 worst the refit
    # gives 0.87 px) and perspective adds the rest (3.26 px measured), while the median point fits to 0.55 px.
    ref_model = motion @ shape.T + t[:, None]
    ref_rms = np.sqrt(np.sum((hotel_w - ref_model) ** 2) / (f * p))
    assert ref_rms == pytest.approx(np.sqrt(np.sum(sv[3:] ** 2) / (f * p)), rel=1e-9)
    assert res.residual_rms_px == pytest.approx(ref_rms, rel=1e-9)
    np.testing.assert_allclose(res.singular_values, sv, rtol=1e-9)
    np.testing.assert_allclose(res.reproject(), ref_model, rtol=0, atol=1e-8)
    # The metric upgrade: the same shape and motion as the reference's, up to one rotation (or reflection).
    q, _ = orthogonal_procrustes(res.shape, shape)
    np.testing.assert_allclose(res.shape @ q, shape, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.vstack([res.rows_i, res.rows_j]) @ q, motion, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.translation, t.reshape(2, f).T, rtol=0, atol=1e-9)
    err = np.hypot(*(hotel_w - ref_model).reshape(2, f, p))
    assert np.median(err) < 0.7
    assert sv[2] > 0.03 * sv[0] and sv[2] > 1.5 * sv[3]  # measured 0.050 and 1.90: a real third dimension
    # Orthographic rows reached: measured within 1% of unit length (the constraints are met in least squares).
    assert np.all(np.abs(np.linalg.norm(motion, axis=1) - 1) < 0.02)
    extent = np.linalg.svd(shape - shape.mean(axis=0), compute_uv=False)
    assert extent[2] > 0.3 * extent[0]  # a house, not a flat card: measured 0.50
    assert np.ptp(shape, axis=0).max() < 1000  # the image is 512 px wide; no blow-up along the depth
    # Planar facets: frame 0 looks at a corner of the model house, so the points left and right of the centre lie
    # near two walls. Fit a plane to the closest 80% of each half; the right wall is flat to a few pixels (median
    # 4.1 px measured) and the walls meet at 79° (a right angle in the model, bent by the perspective the affine
    # model cannot express). A wrong metric upgrade shears the depth and changes that angle freely.
    normals = []
    for half in (res.shape[:, 0] < -30, res.shape[:, 0] > 30):
        x = res.shape[half]
        dist = np.abs((x - np.median(x, axis=0)) @ np.linalg.svd(x - np.median(x, axis=0))[2][2])
        inl = x[dist < np.percentile(dist, 80)]
        normals.append(np.linalg.svd(inl - inl.mean(axis=0))[2][2])
        dist = np.abs((x - inl.mean(axis=0)) @ normals[-1])
    assert np.median(dist) < 8.0
    assert 65 < np.degrees(np.arccos(abs(normals[0] @ normals[1]))) < 95


def test_hotel_missing_data(hotel_w):
    motion, shape, t, *_ = tomasi_kanade(hotel_w)
    mask = np.random.default_rng(0).random((51, 491)) >= 0.3
    obs = np.vstack([mask, mask])
    res = factorize_missing(np.where(obs, hotel_w, np.nan), mask)
    assert res.converged
    # The residual over the observed entries only, recomputed from the returned motion, shape and translation.
    model = np.vstack([res.rows_i, res.rows_j]) @ res.shape.T + res.translation.T.reshape(-1, 1)
    rms = np.sqrt(np.sum(np.where(obs, hotel_w - model, 0.0) ** 2) / mask.sum())
    assert res.residual_rms_px == pytest.approx(rms, rel=1e-9)
    # ALS minimises exactly that error over rank-3 affine models, and the complete-data reference is one of them:
    # it must do at least as well on the observed entries (measured 3.12 against 3.16), and not absurdly better.
    ref = np.sqrt(np.sum(np.where(obs, hotel_w - motion @ shape.T - t[:, None], 0.0) ** 2) / mask.sum())
    assert 0.9 * ref < res.residual_rms_px <= ref
    err, _ = aligned_error(res.shape, shape)
    assert err < 3.0  # px, on a shape ~400 px across (measured 1.9)
