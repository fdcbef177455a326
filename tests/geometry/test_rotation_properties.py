"""Property tests (hypothesis) of raybundle.geometry.rotation against scipy.spatial.transform.Rotation.

Angles are drawn over the whole of [0, π], with extra weight near 0 (where the Taylor series take over) and near π
(where the axis comes from the symmetric part); quaternions are drawn unnormalised, with either sign.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from raybundle.geometry.rotation import (
    angle_between,
    compose_rotvecs,
    matrix_to_quaternion,
    matrix_to_rotvec,
    quaternion_to_matrix,
    quaternion_to_rotvec,
    rotvec_to_matrix,
    rotvec_to_quaternion,
)

EXAMPLES = settings(max_examples=50)

_unit = st.floats(-1.0, 1.0, allow_nan=False)
axes = st.tuples(_unit, _unit, _unit).map(np.array).filter(lambda v: np.linalg.norm(v) > 1e-3).map(
    lambda v: v / np.linalg.norm(v))
angles = st.one_of(
    st.floats(0.0, math.pi),
    st.floats(0.0, 1e-3),  # the series branch (below 1e-4) and just above it
    st.floats(math.pi - 1e-3, math.pi),
)
# θ < π − 1e-6: the angle-axis vector is unique, and sin θ ≫ rounding, so its sign is well determined.
unique_angles = angles.filter(lambda t: t < math.pi - 1e-6)


@st.composite
def rotvecs(draw, angle=angles):
    return draw(angle) * draw(axes)


_coef = st.floats(-2.0, 2.0, allow_nan=False)
quaternions = st.tuples(_coef, _coef, _coef, _coef).map(np.array).filter(lambda q: np.linalg.norm(q) > 1e-3)


def _scipy_quat(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> scipy's scalar-last (x, y, z, w)."""
    return np.array([q[1], q[2], q[3], q[0]])


def _assert_rotation(R: np.ndarray) -> None:
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(R) - 1.0) < 1e-14


@EXAMPLES
@given(rotvecs())
def test_rotvec_to_matrix_is_a_rotation_and_matches_scipy(r):
    R = rotvec_to_matrix(r)
    _assert_rotation(R)
    np.testing.assert_allclose(R, Rotation.from_rotvec(r).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R @ r, r, atol=1e-14)  # the axis is fixed


@EXAMPLES
@given(rotvecs())
def test_matrix_to_rotvec_inverts_rotvec_to_matrix(r):
    back = matrix_to_rotvec(rotvec_to_matrix(r))
    assert np.linalg.norm(back) <= math.pi + 1e-15
    # Always the same rotation (at θ = π both ±π·n are right) …
    assert angle_between(rotvec_to_matrix(back), rotvec_to_matrix(r)) < 1e-13
    # … and the same vector wherever that vector is unique.
    if np.linalg.norm(r) < math.pi - 1e-6:
        np.testing.assert_allclose(back, r, atol=1e-12)
        np.testing.assert_allclose(back, Rotation.from_rotvec(r).as_rotvec(), atol=1e-12)


@EXAMPLES
@given(rotvecs())
def test_rotvec_to_quaternion_matches_scipy_and_the_matrix(r):
    q = rotvec_to_quaternion(r)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-15 and q[0] >= 0.0
    ref = Rotation.from_rotvec(r).as_quat()  # (x, y, z, w), either sign
    np.testing.assert_allclose(_scipy_quat(q), ref * np.sign(ref[3] or 1.0), atol=1e-14)
    np.testing.assert_allclose(quaternion_to_matrix(q), rotvec_to_matrix(r), atol=1e-14)


@EXAMPLES
@given(quaternions)
def test_quaternion_to_matrix_normalises_and_matches_scipy(q):
    R = quaternion_to_matrix(q)
    _assert_rotation(R)
    np.testing.assert_allclose(R, Rotation.from_quat(_scipy_quat(q)).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quaternion_to_matrix(-3.0 * q), R, atol=1e-14)  # q and −q, any scale: one rotation


@EXAMPLES
@given(quaternions)
def test_matrix_to_quaternion_inverts_quaternion_to_matrix(q):
    unit = q / np.linalg.norm(q)
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    assert abs(np.linalg.norm(back) - 1.0) < 1e-15 and back[0] >= 0.0
    # ±unit; the sign is free only when w = 0.
    err = min(np.abs(back - unit).max(), np.abs(back + unit).max())
    assert err < 1e-14
    if unit[0] > 1e-8:
        np.testing.assert_allclose(back, unit, atol=1e-14)


@EXAMPLES
@given(rotvecs())
def test_matrix_to_quaternion_matches_scipy(r):
    R = Rotation.from_rotvec(r).as_matrix()
    q = matrix_to_quaternion(R)
    ref = Rotation.from_matrix(R).as_quat()
    err = min(np.abs(_scipy_quat(q) - ref).max(), np.abs(_scipy_quat(q) + ref).max())
    assert err < 1e-14


@EXAMPLES
@given(quaternions)
def test_quaternion_to_rotvec_matches_scipy(q):
    r = quaternion_to_rotvec(q)
    ref = Rotation.from_quat(_scipy_quat(q))
    assert np.linalg.norm(r) <= math.pi + 1e-15
    assert angle_between(rotvec_to_matrix(r), ref.as_matrix()) < 1e-13
    unit = q / np.linalg.norm(q)
    if abs(unit[0]) > 1e-6:  # away from θ = π the vector is unique
        np.testing.assert_allclose(r, ref.as_rotvec(), atol=1e-12)
        np.testing.assert_allclose(rotvec_to_quaternion(r), unit * np.sign(unit[0]), atol=1e-12)


@EXAMPLES
@given(rotvecs(), rotvecs())
def test_compose_and_angle_between_match_scipy(a, b):
    ra, rb = Rotation.from_rotvec(a), Rotation.from_rotvec(b)
    c = compose_rotvecs(a, b)
    np.testing.assert_allclose(rotvec_to_matrix(c), (ra * rb).as_matrix(), atol=1e-13)
    theta = angle_between(ra.as_matrix(), rb.as_matrix())
    assert 0.0 <= theta <= math.pi
    assert abs(theta - (ra.inv() * rb).magnitude()) < 1e-7  # scipy's magnitude loses digits near 0 and π
    assert abs(angle_between(ra.as_matrix(), rb.as_matrix()) - angle_between(rb.as_matrix(), ra.as_matrix())) < 1e-15


@settings(max_examples=20)
@given(st.lists(rotvecs(), min_size=1, max_size=6))
def test_batches_equal_items(rs):
    batch = np.array(rs)
    Rs = rotvec_to_matrix(batch)
    assert Rs.shape == (len(rs), 3, 3)
    for k, r in enumerate(rs):
        np.testing.assert_allclose(Rs[k], rotvec_to_matrix(r), rtol=0, atol=1e-15)
        np.testing.assert_allclose(matrix_to_rotvec(Rs)[k], matrix_to_rotvec(Rs[k]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(matrix_to_quaternion(Rs)[k], matrix_to_quaternion(Rs[k]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rotvec_to_quaternion(batch)[k], rotvec_to_quaternion(r), rtol=0, atol=1e-15)
