"""Tests for raybundle.geometry.rigid: Rigid3 and Sim3 as b_from_a transforms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import rotvec_to_matrix


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def random_rigid(rng: np.random.Generator) -> Rigid3:
    return Rigid3(Rotation.random(random_state=rng).as_matrix(), rng.normal(scale=3.0, size=3))


def random_sim(rng: np.random.Generator) -> Sim3:
    scale = float(np.exp(rng.normal()))
    return Sim3(scale, Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3))


def homogeneous_apply(M: np.ndarray, points: np.ndarray) -> np.ndarray:
    ph = np.hstack([points, np.ones((len(points), 1))])
    out = ph @ M.T
    return out[:, :3] / out[:, 3:]


MAKERS = {"rigid": random_rigid, "sim": random_sim}


@pytest.fixture(params=sorted(MAKERS))
def make(request):
    return MAKERS[request.param]


def assert_identity(T) -> None:
    np.testing.assert_allclose(T.matrix(), np.eye(4), atol=1e-12)


def test_apply_definition(make, rng):
    T = make(rng)
    x = rng.normal(size=(50, 3))
    s = getattr(T, "scale", 1.0)
    want = s * np.einsum("ij,nj->ni", T.rotation, x) + T.translation
    np.testing.assert_allclose(T.apply(x), want, atol=1e-12)
    assert T.apply(x).shape == (50, 3)
    single = T.apply(x[3])
    assert single.shape == (3,)
    np.testing.assert_allclose(single, want[3], atol=1e-12)
    assert T.apply(np.zeros((0, 3))).shape == (0, 3)


def test_inverse_is_two_sided(make, rng):
    T = make(rng)
    assert_identity(T.compose(T.inverse()))
    assert_identity(T.inverse() @ T)
    x = rng.normal(size=(20, 3))
    np.testing.assert_allclose(T.inverse().apply(T.apply(x)), x, atol=1e-12)
    np.testing.assert_allclose(T.inverse().inverse().matrix(), T.matrix(), atol=1e-12)


def test_compose_applies_other_first(make, rng):
    c_from_b, b_from_a = make(rng), make(rng)
    c_from_a = c_from_b.compose(b_from_a)
    x = rng.normal(size=(30, 3))
    np.testing.assert_allclose(c_from_a.apply(x), c_from_b.apply(b_from_a.apply(x)), atol=1e-12)
    np.testing.assert_allclose((c_from_b @ b_from_a).matrix(), c_from_a.matrix(), atol=1e-15)
    # The order matters: the reverse composition is a different transform.
    assert not np.allclose(b_from_a.compose(c_from_b).apply(x), c_from_a.apply(x))


def test_compose_is_associative(make, rng):
    A, B, C = make(rng), make(rng), make(rng)
    np.testing.assert_allclose(((A @ B) @ C).matrix(), (A @ (B @ C)).matrix(), atol=1e-12)


def test_matrix_is_consistent(make, rng):
    T1, T2 = make(rng), make(rng)
    x = rng.normal(size=(10, 3))
    M = T1.matrix()
    assert M.shape == (4, 4)
    np.testing.assert_array_equal(M[3], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(homogeneous_apply(M, x), T1.apply(x), atol=1e-12)
    np.testing.assert_allclose((T1 @ T2).matrix(), T1.matrix() @ T2.matrix(), atol=1e-12)
    np.testing.assert_allclose(T1.inverse().matrix(), np.linalg.inv(M), atol=1e-12)
    back = type(T1).from_matrix(M)
    np.testing.assert_allclose(back.matrix(), M, atol=1e-14)
    np.testing.assert_allclose(back.rotation, T1.rotation, atol=1e-14)


def test_identity(rng):
    x = rng.normal(size=(10, 3))
    for cls in (Rigid3, Sim3):
        I = cls.identity()
        np.testing.assert_array_equal(I.apply(x), x)
        np.testing.assert_array_equal(I.matrix(), np.eye(4))
        T = random_sim(rng) if cls is Sim3 else random_rigid(rng)
        np.testing.assert_allclose((I @ T).matrix(), T.matrix(), atol=1e-15)
        np.testing.assert_allclose((T @ I).matrix(), T.matrix(), atol=1e-15)


def test_from_rotvec(rng):
    r, t = rng.normal(size=3), rng.normal(size=3)
    T = Rigid3.from_rotvec(r, t)
    np.testing.assert_allclose(T.rotation, rotvec_to_matrix(r), atol=0)
    np.testing.assert_array_equal(T.translation, t)
    S = Sim3.from_rotvec(r, t, scale=2.5)
    assert S.scale == 2.5
    np.testing.assert_allclose(S.apply(np.eye(3)), 2.5 * rotvec_to_matrix(r).T + t, atol=1e-14)
    assert Sim3.from_rotvec(r, t).scale == 1.0
    with pytest.raises(ValueError):
        Rigid3.from_rotvec(np.zeros(4), t)


def test_camera_centre_convention(rng):
    cam_from_world = random_rigid(rng)
    R, t = cam_from_world.rotation, cam_from_world.translation
    centre = cam_from_world.inverse().translation
    np.testing.assert_allclose(centre, -R.T @ t, atol=1e-12)
    np.testing.assert_allclose(cam_from_world.apply(centre), 0.0, atol=1e-12)


def test_sim3_from_rigid_and_mixed_composition(rng):
    rigid, sim = random_rigid(rng), random_sim(rng)
    lifted = Sim3.from_rigid(rigid)
    assert lifted.scale == 1.0
    np.testing.assert_allclose(lifted.matrix(), rigid.matrix(), atol=0)
    np.testing.assert_allclose(Sim3.from_rigid(rigid, 2.0).apply(np.zeros(3)), rigid.translation)
    x = rng.normal(size=(5, 3))
    for T in (rigid @ sim, sim @ rigid):
        assert isinstance(T, Sim3)
    np.testing.assert_allclose((rigid @ sim).apply(x), rigid.apply(sim.apply(x)), atol=1e-12)
    np.testing.assert_allclose((sim @ rigid).apply(x), sim.apply(rigid.apply(x)), atol=1e-12)
    assert isinstance(rigid @ random_rigid(rng), Rigid3)


def test_sim3_scale(rng):
    S = random_sim(rng)
    x, y = rng.normal(size=(2, 3))
    # Distances scale by s.
    d = np.linalg.norm(S.apply(x) - S.apply(y)) / np.linalg.norm(x - y)
    assert d == pytest.approx(S.scale, rel=1e-12)
    assert S.inverse().scale == pytest.approx(1.0 / S.scale, rel=1e-15)
    M = S.matrix()
    assert Sim3.from_matrix(M).scale == pytest.approx(S.scale, rel=1e-13)


@pytest.mark.parametrize(
    "rotation",
    [
        np.diag([1.0, 1.0, -1.0]),  # a reflection: orthonormal, det −1
        2.0 * np.eye(3),
        np.eye(3) + 1e-4,
        np.zeros((3, 3)),
        np.eye(4),
        np.eye(3)[:2],
        np.full((3, 3), np.nan),
    ],
)
def test_invalid_rotation_raises(rotation):
    with pytest.raises(ValueError):
        Rigid3(rotation, np.zeros(3))
    with pytest.raises(ValueError):
        Sim3(1.0, rotation, np.zeros(3))


def test_rotation_tolerance():
    off = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    tiny = np.eye(3) + 1e-9 * off
    np.testing.assert_array_equal(Rigid3(tiny, np.zeros(3)).rotation, tiny)  # within 1e-6: accepted as given
    with pytest.raises(ValueError):
        Rigid3(np.eye(3) + 1e-5 * off, np.zeros(3))  # ‖RᵀR − I‖ ≈ 1e-5: beyond the tolerance


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan, np.inf])
def test_invalid_scale_raises(scale):
    with pytest.raises(ValueError):
        Sim3(scale, np.eye(3), np.zeros(3))


@pytest.mark.parametrize("translation", [np.zeros(2), np.zeros((1, 3)), [0.0, np.nan, 0.0]])
def test_invalid_translation_raises(translation):
    with pytest.raises(ValueError):
        Rigid3(np.eye(3), translation)


def test_from_matrix_rejects_non_transforms(rng):
    M = random_rigid(rng).matrix()
    M[3, 0] = 0.5
    with pytest.raises(ValueError, match="bottom row"):
        Rigid3.from_matrix(M)
    with pytest.raises(ValueError, match="bottom row"):
        Sim3.from_matrix(M)
    # A scaled block is a Sim3 but not a Rigid3.
    S = 3.0 * np.eye(4)
    S[3, 3] = 1.0
    with pytest.raises(ValueError):
        Rigid3.from_matrix(S)
    assert Sim3.from_matrix(S).scale == pytest.approx(3.0)
    R = np.eye(4)
    R[2, 2] = -1.0
    with pytest.raises(ValueError):
        Sim3.from_matrix(R)
    with pytest.raises(ValueError):
        Rigid3.from_matrix(np.eye(3))


def test_apply_rejects_bad_points(make, rng):
    T = make(rng)
    for bad in (np.zeros(2), np.zeros((4, 2)), np.zeros((2, 3, 3))):
        with pytest.raises(ValueError):
            T.apply(bad)


def test_immutability(rng):
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(size=3)
    T = Rigid3(R, t)
    R[0, 0] = 5.0  # the caller's arrays are copied, not aliased
    t[0] = 5.0
    np.testing.assert_allclose(T.rotation.T @ T.rotation, np.eye(3), atol=1e-12)
    assert T.translation[0] != 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        T.translation = np.zeros(3)
    with pytest.raises(ValueError):
        T.rotation[0, 0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        Sim3.identity().scale = 2.0


def test_matmul_with_non_transform_is_type_error(make, rng):
    T = make(rng)
    with pytest.raises(TypeError):
        T @ np.zeros(3)
    with pytest.raises(TypeError):
        T.compose("not a transform")
