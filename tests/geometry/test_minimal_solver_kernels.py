"""Tests for the numba 5-point and P3P solvers behind ``essential_5point`` and ``p3p`` (raybundle.geometry's
``_fivepoint_kernels`` and ``_p3p_kernels``), their batched entry points, and the small dense linear algebra they
share (``_linalg_kernels``)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry import _linalg_kernels, _p3p_kernels
from raybundle.geometry.essential import EssentialBatch, essential_5point, essential_5point_batch
from raybundle.geometry.pnp import P3PBatch, Pose, p3p, p3p_batch
from raybundle.geometry.rotation import random_rotation
from raybundle.synthetic.two_view import make_two_view_scene

TRIALS = 200


def two_view_sample(rng: np.random.Generator, n: int = 5):
    """n exact correspondences y1, y2 (n, 2) of points at depth 4–10 (raybundle.synthetic.two_view, rotation ≤ 30°),
    the true E = [t]×·R (‖t‖ = 1)."""
    scene = make_two_view_scene(rng, n)
    return scene.y1, scene.y2, scene.E


def resection_sample(rng: np.random.Generator):
    """Three world points (3, 3), their unit bearings (3, 3) and the true cam_from_world R, t."""
    R = random_rotation(rng)
    t = -R @ rng.normal(scale=2.0, size=3)
    pc = rng.uniform(4.0, 10.0, size=(3, 1)) * np.column_stack([rng.uniform(-0.4, 0.4, (3, 2)), np.ones(3)])
    return (pc - t) @ R, pc / np.linalg.norm(pc, axis=1, keepdims=True), R, t


def scale_sign_distance(A: np.ndarray, B: np.ndarray) -> float:
    a, b = A / np.linalg.norm(A), B / np.linalg.norm(B)
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


def pose_error(R: np.ndarray, t: np.ndarray, R_true: np.ndarray, t_true: np.ndarray) -> float:
    return max(float(np.max(np.abs(R - R_true))), float(np.linalg.norm(t - t_true) / max(1.0, np.linalg.norm(t_true))))


# --- 5-point ------------------------------------------------------------------------------------------------------


def test_5point_matches_ground_truth_in_200_trials():
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(TRIALS):
        y1, y2, E_true = two_view_sample(rng)
        sols = essential_5point(y1, y2)
        assert 1 <= len(sols) <= 10
        h1, h2 = np.column_stack([y1, np.ones(5)]), np.column_stack([y2, np.ones(5)])
        for E in sols:
            assert E.shape == (3, 3) and E.dtype == np.float64
            assert np.linalg.norm(E) == pytest.approx(np.sqrt(2.0), rel=1e-12)
            assert E.flat[np.argmax(np.abs(E))] > 0.0
            assert np.max(np.abs(np.einsum("ni,ij,nj->n", h2, E, h1))) < 1e-6
        found += min(scale_sign_distance(E, E_true) for E in sols) < 1e-8
    assert found >= 0.99 * TRIALS


def test_5point_overdetermined_and_noisy():
    rng = np.random.default_rng(12)
    for n in (6, 8, 20):
        y1, y2, E_true = two_view_sample(rng, n)
        assert min(scale_sign_distance(E, E_true) for E in essential_5point(y1, y2)) < 1e-8
    y1, y2, E_true = two_view_sample(rng, 50)
    noisy = essential_5point(y1 + 1e-4 * rng.normal(size=y1.shape), y2 + 1e-4 * rng.normal(size=y2.shape))
    assert 1 <= len(noisy) <= 10
    assert min(scale_sign_distance(E, E_true) for E in noisy) < 3e-2  # ≈ 1e-2 here, as before the kernels


def test_5point_degenerate_input_raises():
    rng = np.random.default_rng(13)
    y1, y2, _ = two_view_sample(rng)
    with pytest.raises(DegenerateConfigurationError, match="rank < 5"):
        essential_5point(np.vstack([y1[:3], y1[:2]]), np.vstack([y2[:3], y2[:2]]))
    with pytest.raises(DegenerateConfigurationError, match="rank < 5"):
        essential_5point(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(DegenerateConfigurationError, match="rank < 5"):
        essential_5point(np.repeat(y1[:1], 7, axis=0), np.repeat(y2[:1], 7, axis=0))


def test_5point_batch_matches_single_calls():
    rng = np.random.default_rng(14)
    samples = [two_view_sample(rng) for _ in range(30)]
    y1 = np.stack([s[0] for s in samples])
    y2 = np.stack([s[1] for s in samples])
    y1[7, 3:] = y1[7, :2]  # a degenerate sample: repeated points
    y2[7, 3:] = y2[7, :2]
    batch = essential_5point_batch(y1, y2)
    assert isinstance(batch, EssentialBatch)
    E, counts = batch
    assert E.shape == (30, 10, 3, 3) and counts.shape == (30,) and counts.dtype == np.int64
    assert counts[7] == 0
    for s in range(30):
        if s == 7:
            continue
        single = essential_5point(y1[s], y2[s])
        assert counts[s] == len(single)
        np.testing.assert_allclose(E[s, : counts[s]], np.array(single), atol=1e-12)
        assert min(scale_sign_distance(M, samples[s][2]) for M in E[s, : counts[s]]) < 1e-8


def test_5point_batch_bad_input():
    rng = np.random.default_rng(15)
    y = rng.normal(size=(4, 5, 2))
    with pytest.raises(ValueError, match="y1 must have shape"):
        essential_5point_batch(y[0], y[0])
    with pytest.raises(ValueError, match="y2 must have shape"):
        essential_5point_batch(y, y[:3])
    with pytest.raises(ValueError, match="at least 5"):
        essential_5point_batch(y[:, :4], y[:, :4])
    bad = y.copy()
    bad[2, 1, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        essential_5point_batch(bad, y)
    E, counts = essential_5point_batch(np.zeros((0, 5, 2)), np.zeros((0, 5, 2)))
    assert E.shape == (0, 10, 3, 3) and counts.shape == (0,)


# --- P3P ----------------------------------------------------------------------------------------------------------


def test_p3p_matches_ground_truth_in_200_trials():
    rng = np.random.default_rng(21)
    found = 0
    for _ in range(TRIALS):
        X, bearings, R_true, t_true = resection_sample(rng)
        poses = p3p(X, bearings)
        assert 1 <= len(poses) <= 4
        for pose in poses:
            assert isinstance(pose, Pose) and pose.R.shape == (3, 3) and pose.t.shape == (3,)
            np.testing.assert_allclose(pose.R @ pose.R.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(pose.R) == pytest.approx(1.0)
            q = X @ pose.R.T + pose.t  # each point on its ray, in front
            assert np.all(np.einsum("ij,ij->i", q, bearings) > 0.0)
            np.testing.assert_allclose(np.cross(q / np.linalg.norm(q, axis=1, keepdims=True), bearings), 0.0,
                                       atol=1e-7)
        found += min(pose_error(p.R, p.t, R_true, t_true) for p in poses) < 1e-8
    assert found >= 0.99 * TRIALS


def test_p3p_degenerate_input():
    X = np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 6.0], [0.0, 1.0, 7.0]])
    y = X / np.linalg.norm(X, axis=1, keepdims=True)
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        p3p(np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 6.0], [2.0, 2.0, 7.0]]), y)
    with pytest.raises(DegenerateConfigurationError, match="collinear"):
        p3p(np.vstack([X[:2], X[:1]]), y)
    with pytest.raises(DegenerateConfigurationError, match="parallel"):
        p3p(X, np.vstack([y[0], -y[0], y[2]]))
    with pytest.raises(ValueError, match=r"bearings\[1\] has zero length"):
        p3p(X, np.vstack([y[0], np.zeros(3), y[2]]))
    # Mutually orthogonal rays need λ1² = (a12 + a13 − a23) / 2 > 0: a triangle obtuse at X0 has no pose.
    obtuse = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.1, 0.0]])
    assert p3p(obtuse, np.eye(3)) == []
    assert p3p_batch(obtuse[None], np.eye(3)[None]).counts.tolist() == [0]


def test_p3p_batch_matches_single_calls():
    rng = np.random.default_rng(22)
    samples = [resection_sample(rng) for _ in range(30)]
    X = np.stack([s[0] for s in samples])
    y = np.stack([s[1] for s in samples])
    X[4, 2] = X[4, 0]  # degenerate: coincident world points
    y[9, 1] = y[9, 0]  # degenerate: parallel bearings
    batch = p3p_batch(X, y)
    assert isinstance(batch, P3PBatch)
    R, t, counts = batch
    assert R.shape == (30, 4, 3, 3) and t.shape == (30, 4, 3) and counts.shape == (30,)
    assert counts[4] == 0 and counts[9] == 0
    for s in range(30):
        if s in (4, 9):
            continue
        single = p3p(X[s], y[s])
        assert counts[s] == len(single)
        np.testing.assert_allclose(R[s, : counts[s]], np.array([p.R for p in single]), atol=1e-12)
        np.testing.assert_allclose(t[s, : counts[s]], np.array([p.t for p in single]), atol=1e-12)
        _, _, R_true, t_true = samples[s]
        assert min(pose_error(R[s, k], t[s, k], R_true, t_true) for k in range(counts[s])) < 1e-8


def test_p3p_batch_bad_input():
    rng = np.random.default_rng(23)
    X, y, _, _ = resection_sample(rng)
    with pytest.raises(ValueError, match="points3d must have shape"):
        p3p_batch(X, y)
    with pytest.raises(ValueError, match="bearings must have shape"):
        p3p_batch(X[None], y[None, :2])
    with pytest.raises(ValueError, match="non-finite"):
        p3p_batch(X[None], np.full((1, 3, 3), np.nan))
    with pytest.raises(ValueError, match=r"bearings\[0, 2\] has zero length"):
        p3p_batch(X[None], np.vstack([y[:2], np.zeros((1, 3))])[None])
    R, t, counts = p3p_batch(np.zeros((0, 3, 3)), np.zeros((0, 3, 3)))
    assert R.shape == (0, 4, 3, 3) and t.shape == (0, 4, 3) and counts.shape == (0,)


# --- shared linear algebra ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("rows", [3, 5, 7, 9, 20])
def test_right_singular_vectors_match_numpy(rows):
    rng = np.random.default_rng(rows)
    for _ in range(20):
        A = rng.normal(size=(rows, 9)) * 10.0 ** rng.uniform(-2, 2, size=9)
        s, V = _linalg_kernels.right_singular_vectors(A)
        _, s_ref, Vt_ref = np.linalg.svd(A)
        np.testing.assert_allclose(s[: len(s_ref)], s_ref, atol=1e-13 * s_ref[0])
        np.testing.assert_allclose(s[len(s_ref) :], 0.0)
        np.testing.assert_allclose(V.T @ V, np.eye(9), atol=1e-13)
        # The trailing subspace (singular values 6-9) is the same as numpy's.
        np.testing.assert_allclose(V[:, 5:] @ V[:, 5:].T, Vt_ref[5:].T @ Vt_ref[5:], atol=1e-10)
        np.testing.assert_allclose(np.linalg.norm(A @ V, axis=0), s, atol=1e-12 * s_ref[0])


def test_nearest_rotation_matches_svd_formula():
    rng = np.random.default_rng(31)
    for _ in range(100):
        M = rng.normal(size=(3, 3))
        U, _, Vt = np.linalg.svd(M)
        expected = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        np.testing.assert_allclose(_linalg_kernels.nearest_rotation(M), expected, atol=1e-12)
    R = random_rotation(rng)
    np.testing.assert_allclose(_linalg_kernels.nearest_rotation(3.0 * R), R, atol=1e-14)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 10])
def test_hessenberg_eigenvalues_match_numpy(n):
    rng = np.random.default_rng(40 + n)
    for _ in range(50):
        A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-2, 2, size=(n, 1))
        H = np.ascontiguousarray(scipy.linalg.hessenberg(A))
        wr, wi = np.empty(n), np.empty(n)
        assert _linalg_kernels.hessenberg_eigenvalues(H, wr, wi)
        expected = np.linalg.eigvals(A)
        np.testing.assert_allclose(np.sort_complex(wr + 1j * wi), np.sort_complex(expected),
                                   atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize(
    "coeffs",
    [[1.0, -6.0, 11.0, -6.0], [0.0, 1.0, -3.0, 2.0], [2.0, -3.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0],
     [0.0, 0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 0.0], [1e-9, 1.0, 2.0, -3.0]],
)
def test_polynomial_real_roots_match_numpy(coeffs):
    c = np.array(coeffs)
    out = np.empty(3)
    got = np.sort(out[: _linalg_kernels.polynomial_real_roots(c, out)])
    ref = np.roots(c) if np.any(c) else np.zeros(0, complex)
    ref = np.sort(ref[np.abs(ref.imag) <= 1e-6 * np.maximum(1.0, np.abs(ref))].real)
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-12)


def test_cubic_closed_form_matches_numpy_on_random_cubics():
    # Cubics take the closed form (Cardano / trigonometric) unless it is too close to call; either way the roots
    # are numpy's. Roots spread over 6 orders of magnitude, one or three real, and the whole polynomial scaled.
    rng = np.random.default_rng(62)
    out = np.empty(3)
    closed = 0
    for trial in range(2000):
        if trial % 2:
            c = np.poly(rng.normal(size=3) * 10.0 ** rng.uniform(-3, 3))
        else:
            z = complex(rng.normal(), 10.0 ** rng.uniform(-2, 1))
            c = np.real(np.poly([z, z.conjugate(), rng.normal() * 10.0 ** rng.uniform(-3, 3)]))
        c = np.ascontiguousarray(c * 10.0 ** rng.uniform(-6, 6))
        closed += _linalg_kernels._cubic_real_roots(c[0], c[1], c[2], c[3], np.empty(3)) > 0
        got = np.sort(out[: _linalg_kernels.polynomial_real_roots(c, out)])
        ref = np.roots(c)
        ref = np.sort(ref[np.abs(ref.imag) <= 1e-6 * np.maximum(1.0, np.abs(ref))].real)
        assert got.shape == ref.shape, (c, got, ref)
        # Two roots a few parts in a thousand apart are conditioned so that the last digits differ.
        np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-12 * np.abs(ref).max())
    assert closed > 1800  # the closed form, not the fallback, answered almost all


def test_cubic_closed_form_leaves_ill_conditioned_cubics_to_the_companion_matrix():
    # A near-double root and a complex pair next to the real axis: too close to call, so the companion matrix
    # decides, as numpy does. A tiny leading coefficient: the closed form would lose the small roots in
    # cancellation and declines too (the unbalanced companion matrix finds only the large root there exactly).
    out = np.empty(3)
    for c in (np.poly([0.5, 0.5 + 1e-9, 2.0]), np.real(np.poly([1.0 + 1e-9j, 1.0 - 1e-9j, -3.0]))):
        c = np.ascontiguousarray(c, dtype=float)
        assert _linalg_kernels._cubic_real_roots(c[0], c[1], c[2], c[3], out) == 0
        got = np.sort(out[: _linalg_kernels.polynomial_real_roots(c, out)])
        ref = np.roots(c)
        ref = np.sort(ref[np.abs(ref.imag) <= 1e-6 * np.maximum(1.0, np.abs(ref))].real)
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, rtol=1e-6)
    c = np.array([1e-11, -2e6, 8e4, 15.0])
    assert _linalg_kernels._cubic_real_roots(c[0], c[1], c[2], c[3], out) == 0
    assert _linalg_kernels.polynomial_real_roots(c, out) == 3
    np.testing.assert_allclose(out.max(), 2e17, rtol=1e-9)


def test_sturm_real_roots_match_numpy_on_degree_10():
    # The 5-point problem's polynomial: degree 10, 0 to 10 real roots of order 0.01 to 100, complex pairs between.
    rng = np.random.default_rng(61)
    out = np.empty(10)
    for _ in range(300):
        num_real = 10 - 2 * int(rng.integers(0, 6))
        roots = rng.normal(size=num_real) * rng.choice([0.1, 1.0, 10.0])
        c = np.poly(roots) if num_real else np.ones(1)
        for _ in range((10 - num_real) // 2):
            c = np.polymul(c, [1.0, rng.uniform(-1.0, 1.0), rng.uniform(1.0, 5.0)])  # b² < 4c: a complex pair
        c *= rng.uniform(0.01, 100.0)
        got = out[: _linalg_kernels.sturm_real_roots(np.ascontiguousarray(c), out)]
        assert np.all(np.diff(got) > 0)  # distinct, ascending
        assert len(got) == num_real
        np.testing.assert_allclose(got, np.sort(roots), rtol=1e-7, atol=1e-9)
    assert _linalg_kernels.sturm_real_roots(np.array([0.0, 0.0, 2.0]), out) == 0
    n = _linalg_kernels.sturm_real_roots(np.array([0.0, 1.0, 0.0, -4.0]), out)  # x² − 4 behind a zero
    np.testing.assert_allclose(out[:n], [-2.0, 2.0])
    small = np.full(4, np.nan)
    assert _linalg_kernels.sturm_real_roots(np.poly([1.0, 2.0, 3.0, 4.0, 5.0]), small[:2]) == 2  # out caps it
    assert np.all(np.isnan(small[2:]))  # nothing written past the end


def test_5point_ransac_samples_match_the_exact_rank_test():
    # RANSAC's sample kernel tests the rank on the QR factor instead of the singular values: the same null space,
    # hence the same solutions, and exactly degenerate samples are rejected all the same.
    rng = np.random.default_rng(16)
    samples = [two_view_sample(rng, 8) for _ in range(40)]
    y1 = np.ascontiguousarray(np.concatenate([s[0] for s in samples]))
    y2 = np.ascontiguousarray(np.concatenate([s[1] for s in samples]))
    idx = np.arange(320).reshape(40, 8)[:, :5].copy()
    idx[3] = [24, 25, 26, 24, 25]  # repeated points: rank < 5
    from raybundle.geometry.essential import _essential_5point_samples

    E, owner = _essential_5point_samples(y1, y2, idx, 1e-12)
    assert 3 not in owner.tolist()
    for s in range(40):
        if s == 3:
            continue
        single = np.array(essential_5point(y1[idx[s]], y2[idx[s]]))
        np.testing.assert_allclose(E[owner == s], single, atol=1e-12)


def test_symmetric_eig3_and_small_solve():
    rng = np.random.default_rng(60)
    w, E = np.empty(3), np.empty((3, 3))
    for _ in range(100):
        D = rng.normal(size=(3, 3))
        D = D + D.T
        _p3p_kernels._symmetric_eig3(D, w, E)
        np.testing.assert_allclose(np.sort(w), np.linalg.eigvalsh(D), atol=1e-13 * np.abs(D).max())
        np.testing.assert_allclose(D @ E, E * w, atol=1e-13 * np.abs(D).max())
        np.testing.assert_allclose(E.T @ E, np.eye(3), atol=1e-14)
        A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
        X = B.copy()
        assert _linalg_kernels.solve_in_place(A.copy(), X)
        np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-9, atol=1e-12)
    assert not _linalg_kernels.solve_in_place(np.zeros((3, 3)), np.ones((3, 1)))
