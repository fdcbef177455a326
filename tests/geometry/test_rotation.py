"""Tests for raybundle.geometry.rotation, checked against scipy.spatial.transform.Rotation."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from raybundle.geometry.rotation import (
    angle_between,
    compose_rotvecs,
    matrix_to_quaternion,
    matrix_to_rotvec,
    nearest_rotation,
    quaternion_to_matrix,
    quaternion_to_rotvec,
    rotvec_to_matrix,
    rotvec_to_quaternion,
    skew,
)

N = 200


def random_axes(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_rotvecs(rng: np.random.Generator, n: int, max_angle: float = np.pi) -> np.ndarray:
    return random_axes(rng, n) * rng.uniform(0.0, max_angle, size=(n, 1))


def scipy_quat_wxyz(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rotvec).as_quat()[..., [3, 0, 1, 2]]


def assert_same_up_to_sign(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """Each row of a equals the matching row of b or its negation."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    assert err.max() <= atol, err.max()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


# ---------------------------------------------------------------- shapes and batching


@pytest.mark.parametrize(
    ("func", "item_in", "item_out"),
    [
        (rotvec_to_matrix, (3,), (3, 3)),
        (matrix_to_rotvec, (3, 3), (3,)),
        (quaternion_to_matrix, (4,), (3, 3)),
        (matrix_to_quaternion, (3, 3), (4,)),
        (rotvec_to_quaternion, (3,), (4,)),
        (quaternion_to_rotvec, (4,), (3,)),
        (skew, (3,), (3, 3)),
    ],
)
def test_single_and_batch_shapes(func, item_in, item_out, rng):
    rotvecs = random_rotvecs(rng, 5)
    makers = {(3,): rotvecs, (3, 3): rotvec_to_matrix(rotvecs), (4,): rotvec_to_quaternion(rotvecs)}
    batch = makers[item_in]
    out = func(batch)
    assert out.shape == (5, *item_out)
    assert out.dtype == np.float64
    single = func(batch[2])
    assert single.shape == item_out
    np.testing.assert_allclose(single, out[2], rtol=0, atol=1e-15)
    assert func(np.zeros((0, *item_in)) + (1.0 if item_in == (4,) else 0.0)).shape == (0, *item_out)


@pytest.mark.parametrize(
    ("func", "bad"),
    [
        (rotvec_to_matrix, np.zeros(4)),
        (rotvec_to_matrix, np.zeros((2, 2, 3))),
        (rotvec_to_matrix, np.zeros((5, 2))),
        (rotvec_to_matrix, np.array([0.0, np.nan, 0.0])),
        (matrix_to_rotvec, np.eye(4)),
        (matrix_to_rotvec, np.zeros((3, 4))),
        (matrix_to_rotvec, np.zeros(9)),
        (matrix_to_quaternion, np.zeros((2, 3, 2))),
        (quaternion_to_matrix, np.zeros(3)),
        (quaternion_to_matrix, np.zeros((2, 3))),
        (quaternion_to_rotvec, np.array([1.0, 0.0, np.inf, 0.0])),
        (rotvec_to_quaternion, np.zeros((3, 4))),
        (skew, np.zeros(2)),
    ],
)
def test_bad_shapes_raise(func, bad):
    with pytest.raises(ValueError):
        func(bad)


@pytest.mark.parametrize("func", [quaternion_to_matrix, quaternion_to_rotvec])
def test_zero_quaternion_raises(func):
    with pytest.raises(ValueError, match="zero norm"):
        func(np.zeros(4))
    batch = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"q\[1\]"):
        func(batch)


def test_inputs_not_mutated(rng):
    r = random_rotvecs(rng, 10)
    q = 3.0 * rotvec_to_quaternion(r)
    R = rotvec_to_matrix(r)
    r0, q0, R0 = r.copy(), q.copy(), R.copy()
    rotvec_to_matrix(r), quaternion_to_matrix(q), quaternion_to_rotvec(q)
    matrix_to_rotvec(R), matrix_to_quaternion(R), compose_rotvecs(r, r), angle_between(R, R)
    np.testing.assert_array_equal(r, r0)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(R, R0)


# ---------------------------------------------------------------- against scipy


def test_rotvec_to_matrix_matches_scipy(rng):
    r = random_rotvecs(rng, N, max_angle=2.0 * np.pi)
    np.testing.assert_allclose(rotvec_to_matrix(r), Rotation.from_rotvec(r).as_matrix(), rtol=0, atol=1e-14)


def test_matrices_are_rotations(rng):
    R = rotvec_to_matrix(random_rotvecs(rng, N, max_angle=2.0 * np.pi))
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    Rq = quaternion_to_matrix(rng.normal(size=(N, 4)))
    np.testing.assert_allclose(np.swapaxes(Rq, 1, 2) @ Rq, np.broadcast_to(np.eye(3), Rq.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rq), 1.0, atol=1e-14)


def test_matrix_to_rotvec_matches_scipy(rng):
    r = random_rotvecs(rng, N, max_angle=np.pi - 1e-3)
    R = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(matrix_to_rotvec(R), Rotation.from_matrix(R).as_rotvec(), rtol=0, atol=1e-13)


def test_quaternions_match_scipy(rng):
    r = random_rotvecs(rng, N)
    want = scipy_quat_wxyz(r)
    assert_same_up_to_sign(rotvec_to_quaternion(r), want, atol=1e-15)
    assert_same_up_to_sign(matrix_to_quaternion(Rotation.from_rotvec(r).as_matrix()), want, atol=1e-14)
    q = rng.normal(size=(N, 4))
    scipy_R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(quaternion_to_matrix(q), scipy_R, rtol=0, atol=1e-14)
    np.testing.assert_allclose(quaternion_to_rotvec(q), Rotation.from_matrix(scipy_R).as_rotvec(), atol=1e-13)


def test_hamilton_convention_quarter_turn_about_z():
    h = np.sqrt(0.5)
    R = quaternion_to_matrix([h, 0.0, 0.0, h])
    np.testing.assert_allclose(R, [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rotvec_to_quaternion([0.0, 0.0, np.pi / 2]), [h, 0.0, 0.0, h], atol=1e-15)


# ---------------------------------------------------------------- nearest rotation


def test_nearest_rotation_matches_scipy_kabsch_and_polar(rng):
    M = rng.normal(size=(N, 3, 3))  # about half with det < 0, where the reflection fix matters
    R = nearest_rotation(M)
    assert R.shape == (N, 3, 3)
    assert nearest_rotation(M[0]).shape == (3, 3)
    np.testing.assert_allclose(nearest_rotation(M[0]), R[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    det = np.linalg.det(M)
    assert 0 < np.count_nonzero(det < 0) < N
    for k in range(N):
        # scipy's Kabsch maximises tr(Cᵀ·Σ a_i·b_iᵀ); a = Mᵀ (rows = columns of M) and b = I make that sum M.
        kabsch = Rotation.align_vectors(M[k].T, np.eye(3))[0].as_matrix()
        np.testing.assert_allclose(R[k], kabsch, rtol=0, atol=1e-8)
        if det[k] > 0:  # then the orthogonal polar factor is itself a rotation
            np.testing.assert_allclose(R[k], polar(M[k])[0], rtol=0, atol=1e-12)


def test_nearest_rotation_of_rotations_and_rank_two(rng):
    Q = Rotation.from_rotvec(random_rotvecs(rng, 20)).as_matrix()
    np.testing.assert_allclose(nearest_rotation(Q), Q, rtol=0, atol=1e-14)
    # A rotation times a symmetric positive (semi-)definite matrix of rank ≥ 2 projects back onto that rotation.
    np.testing.assert_allclose(nearest_rotation(Q @ np.diag([3.0, 0.5, 1e-9])), Q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(nearest_rotation(Q @ np.diag([3.0, 0.5, 0.0])), Q, rtol=0, atol=1e-13)


def test_nearest_rotation_bad_input():
    for bad in (np.eye(2), np.zeros((3, 4)), np.zeros(9), np.zeros((2, 3, 3, 3))):
        with pytest.raises(ValueError, match="shape"):
            nearest_rotation(bad)
    M = np.eye(3)
    M[1, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        nearest_rotation(M)


# ---------------------------------------------------------------- round trips


def test_round_trips_random(rng):
    r = random_rotvecs(rng, N)
    R = rotvec_to_matrix(r)
    q = rotvec_to_quaternion(r)
    np.testing.assert_allclose(matrix_to_rotvec(R), r, rtol=0, atol=1e-13)
    np.testing.assert_allclose(quaternion_to_rotvec(q), r, rtol=0, atol=1e-13)
    np.testing.assert_allclose(matrix_to_quaternion(R), q, rtol=0, atol=1e-14)
    np.testing.assert_allclose(quaternion_to_matrix(q), R, rtol=0, atol=1e-14)
    np.testing.assert_allclose(quaternion_to_rotvec(matrix_to_quaternion(R)), r, rtol=0, atol=1e-13)
    np.testing.assert_allclose(matrix_to_rotvec(quaternion_to_matrix(q)), r, rtol=0, atol=1e-13)


def test_quaternion_outputs_are_unit_with_nonnegative_w(rng):
    r = random_rotvecs(rng, N, max_angle=2.0 * np.pi)  # angles beyond π give w < 0 before canonicalising
    for q in (rotvec_to_quaternion(r), matrix_to_quaternion(rotvec_to_matrix(r))):
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
        assert np.all(q[:, 0] >= 0.0)


def test_quaternion_input_is_normalised(rng):
    q = rng.normal(size=(N, 4))
    unit = q / np.linalg.norm(q, axis=1, keepdims=True)
    scale = rng.uniform(1e-6, 1e6, size=(N, 1))
    np.testing.assert_allclose(quaternion_to_matrix(scale * q), quaternion_to_matrix(unit), atol=1e-14)
    np.testing.assert_allclose(quaternion_to_matrix(-q), quaternion_to_matrix(q), atol=1e-14)
    np.testing.assert_allclose(quaternion_to_rotvec(-scale * q), quaternion_to_rotvec(unit), atol=1e-13)


@pytest.mark.parametrize("angle", [1e-12, 1e-8, 1e-6, 1e-4, 1e-3])
def test_small_angles(angle, rng):
    axes = random_axes(rng, 50)
    r = axes * angle
    R = rotvec_to_matrix(r)
    np.testing.assert_allclose(R, Rotation.from_rotvec(r).as_matrix(), rtol=0, atol=3e-16)
    # Relative accuracy: the recovered rotvec keeps all its digits even though R is within 1e-12 of I.
    np.testing.assert_allclose(matrix_to_rotvec(R), r, rtol=1e-12, atol=0)
    q = rotvec_to_quaternion(r)
    np.testing.assert_allclose(q[:, 1:], np.sin(0.5 * angle) * axes, rtol=1e-14, atol=0)
    np.testing.assert_allclose(quaternion_to_rotvec(q), r, rtol=1e-12, atol=0)
    np.testing.assert_allclose(quaternion_to_rotvec(matrix_to_quaternion(R)), r, rtol=1e-10, atol=0)
    np.testing.assert_allclose(angle_between(np.eye(3), R), angle, rtol=1e-12)


def test_exactly_zero_is_exact_and_warning_free():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(rotvec_to_matrix(np.zeros(3)), np.eye(3))
        np.testing.assert_array_equal(matrix_to_rotvec(np.eye(3)), np.zeros(3))
        np.testing.assert_array_equal(rotvec_to_quaternion(np.zeros(3)), [1.0, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(matrix_to_quaternion(np.eye(3)), [1.0, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(quaternion_to_rotvec([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
        np.testing.assert_array_equal(quaternion_to_matrix([2.0, 0.0, 0.0, 0.0]), np.eye(3))
        assert angle_between(np.eye(3), np.eye(3)) == 0.0
        assert not np.any(np.isnan(matrix_to_rotvec(np.stack([np.eye(3)] * 4))))


@pytest.mark.parametrize("offset", [1e-3, 1e-6, 1e-9, 1e-12])
def test_near_pi(offset, rng):
    angle = np.pi - offset
    r = random_axes(rng, 100) * angle
    R = rotvec_to_matrix(r)
    np.testing.assert_allclose(R, Rotation.from_rotvec(r).as_matrix(), rtol=0, atol=1e-14)
    # Just below π the sign of the axis is still determined, and must be recovered.
    back = matrix_to_rotvec(R)
    np.testing.assert_allclose(back, r, rtol=0, atol=1e-12)
    assert np.all(np.linalg.norm(back, axis=1) <= np.pi)
    np.testing.assert_allclose(quaternion_to_rotvec(matrix_to_quaternion(R)), r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(quaternion_to_rotvec(rotvec_to_quaternion(r)), r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(angle_between(np.eye(3), R), angle, rtol=0, atol=1e-13)


def test_exactly_pi(rng):
    axes = np.vstack([np.eye(3), -np.eye(3), random_axes(rng, 100)])
    r = np.pi * axes
    R = rotvec_to_matrix(r)
    # R = 2·n·nᵀ − I at θ = π.
    np.testing.assert_allclose(R, 2.0 * axes[:, :, None] * axes[:, None, :] - np.eye(3), atol=1e-15)
    back = matrix_to_rotvec(R)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.pi, rtol=0, atol=1e-14)
    assert_same_up_to_sign(back, r, atol=1e-14)  # ±π·n are the same rotation
    np.testing.assert_allclose(rotvec_to_matrix(back), R, atol=1e-14)
    q = matrix_to_quaternion(R)
    np.testing.assert_allclose(q[:, 0], 0.0, atol=1e-15)
    assert_same_up_to_sign(q[:, 1:], axes, atol=1e-15)
    assert_same_up_to_sign(quaternion_to_rotvec(q), r, atol=1e-14)
    np.testing.assert_allclose(angle_between(np.eye(3), R), np.pi, rtol=0, atol=1e-14)


def test_angles_beyond_pi_fold_into_zero_to_pi(rng):
    r = random_axes(rng, N) * rng.uniform(np.pi + 1e-3, 2.0 * np.pi - 1e-3, size=(N, 1))
    R = rotvec_to_matrix(r)
    for back in (matrix_to_rotvec(R), quaternion_to_rotvec(rotvec_to_quaternion(r))):
        assert np.all(np.linalg.norm(back, axis=1) <= np.pi)
        np.testing.assert_allclose(rotvec_to_matrix(back), R, atol=1e-14)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_shepperd_branches(axis, rng):
    # Half turns and near-half turns about each coordinate axis make each diagonal entry the pivot in turn.
    for angle in (np.pi, np.pi - 1e-7, 2.5):
        r = np.zeros(3)
        r[axis] = angle
        r = r + 1e-3 * rng.normal(size=3)
        q = matrix_to_quaternion(rotvec_to_matrix(r))
        assert_same_up_to_sign(q, scipy_quat_wxyz(r), atol=1e-14)


# ---------------------------------------------------------------- skew, compose, angle


def test_skew(rng):
    a, b = rng.normal(size=(2, N, 3))
    K = skew(a)
    np.testing.assert_allclose(K @ b[..., None], np.cross(a, b)[..., None], atol=1e-14)
    np.testing.assert_array_equal(K, -np.swapaxes(K, 1, 2))
    np.testing.assert_array_equal(skew(a[0]), K[0])


def test_compose_rotvecs_equals_matrix_product(rng):
    a = random_rotvecs(rng, N)
    b = random_rotvecs(rng, N)
    c = compose_rotvecs(a, b)
    assert c.shape == (N, 3)
    np.testing.assert_allclose(rotvec_to_matrix(c), rotvec_to_matrix(a) @ rotvec_to_matrix(b), atol=1e-14)
    assert np.all(np.linalg.norm(c, axis=1) <= np.pi)
    want = (Rotation.from_rotvec(a) * Rotation.from_rotvec(b)).as_matrix()
    np.testing.assert_allclose(rotvec_to_matrix(c), want, atol=1e-14)


def test_compose_rotvecs_identities_and_broadcasting(rng):
    a = random_rotvecs(rng, 20, max_angle=np.pi - 1e-2)
    np.testing.assert_allclose(compose_rotvecs(a, -a), 0.0, atol=1e-14)
    np.testing.assert_allclose(compose_rotvecs(a, np.zeros(3)), a, atol=1e-13)
    np.testing.assert_allclose(compose_rotvecs(np.zeros(3), a), a, atol=1e-13)
    # Same axis: angles add.
    np.testing.assert_allclose(compose_rotvecs(0.25 * a, 0.5 * a), 0.75 * a, atol=1e-13)
    # A single left update broadcasts over a batch and matches the per-item result.
    delta = 1e-6 * rng.normal(size=3)
    batch = compose_rotvecs(delta, a)
    np.testing.assert_allclose(batch[7], compose_rotvecs(delta, a[7]), atol=1e-15)
    assert compose_rotvecs(delta, a[7]).shape == (3,)
    with pytest.raises(ValueError, match="batch sizes"):
        compose_rotvecs(a, a[:5])


def test_angle_between(rng):
    r1 = random_rotvecs(rng, N)
    r2 = random_rotvecs(rng, N)
    R1, R2 = rotvec_to_matrix(r1), rotvec_to_matrix(r2)
    theta = angle_between(R1, R2)
    assert theta.shape == (N,)
    want = (Rotation.from_matrix(R1).inv() * Rotation.from_matrix(R2)).magnitude()
    np.testing.assert_allclose(theta, want, atol=1e-13)
    np.testing.assert_allclose(angle_between(R2, R1), theta, atol=1e-14)
    assert np.all((theta >= 0.0) & (theta <= np.pi))
    # R2 = R1·exp(δ) has angle ‖δ‖, also for tiny δ where arccos of the trace would lose all digits.
    for size in (1.0, 1e-5, 1e-9):
        delta = random_axes(rng, N) * size
        got = angle_between(R1, R1 @ rotvec_to_matrix(delta))
        np.testing.assert_allclose(got, size, rtol=1e-6)
    single = angle_between(R1[0], R2[0])
    assert isinstance(single, float)
    assert single == pytest.approx(theta[0], abs=1e-15)
    np.testing.assert_allclose(angle_between(np.eye(3), R2), np.linalg.norm(r2, axis=1), atol=1e-13)
    with pytest.raises(ValueError):
        angle_between(R1, R2[:3])
    with pytest.raises(ValueError):
        angle_between(np.eye(3), np.eye(4))
