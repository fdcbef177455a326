"""Conversions between 3D rotation representations: angle-axis vectors, rotation matrices, unit quaternions.

Angle-axis to matrix is Rodrigues' formula, with Taylor series for sin(θ)/θ and (1 − cos θ)/θ² at small θ.
Matrix to angle-axis takes θ = atan2(‖vee(R − Rᵀ)‖/2, (tr R − 1)/2), which is accurate at both ends of
[0, π]; beyond π/2 the axis comes from the symmetric part (R + Rᵀ)/2 − cos θ·I = (1 − cos θ)·n·nᵀ (its
largest diagonal column), with the sign taken from the skew part. Matrix to quaternion is Shepperd's method
(S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1(3), 1978).

Quaternions are Hamilton, stored (w, x, y, z) as in COLMAP, and returned with w ≥ 0. Every function takes one
item or a row-stacked batch — rotvec (3,) or (N, 3), matrix (3, 3) or (N, 3, 3), quaternion (4,) or (N, 4) —
and returns the same batching.
"""

from __future__ import annotations

import numpy as np

from raybundle._validation import as_array

__all__ = [
    "angle_between",
    "compose_rotvecs",
    "matrix_to_quaternion",
    "matrix_to_rotvec",
    "nearest_rotation",
    "quaternion_to_matrix",
    "quaternion_to_rotvec",
    "random_rotation",
    "rotvec_to_matrix",
    "rotvec_to_quaternion",
    "skew",
]

# Below this angle (radians) the series replace the closed forms; their truncation error is O(θ⁶) ≈ 1e-24.
_SMALL_ANGLE = 1e-4
# A quaternion whose norm is below this is treated as zero.
_MIN_QUATERNION_NORM = 1e-12


def _batched(name: str, value, item_shape: tuple[int, ...]) -> tuple[np.ndarray, bool]:
    """Validate ``value`` as one item of ``item_shape`` or a batch (N, *item_shape).

    Returns (batch, was_single); a single item comes back as a batch of one.
    """
    ndim = np.ndim(value)
    if ndim == len(item_shape):
        return as_array(name, value, item_shape)[np.newaxis], True
    return as_array(name, value, (None, *item_shape)), False


def _unbatch(arr: np.ndarray, single: bool) -> np.ndarray:
    return arr[0] if single else arr


def _broadcast_pair(name_a: str, a: np.ndarray, name_b: str, b: np.ndarray) -> None:
    """Raise ValueError unless two batches have equal length or one of them holds a single item."""
    if len(a) != len(b) and len(a) != 1 and len(b) != 1:
        raise ValueError(f"{name_a} and {name_b} batch sizes differ: {len(a)} vs {len(b)}")


def _skew_batch(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def _vee_skew_part(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 3): vee((R − Rᵀ)/2), which equals sin θ · n for a rotation."""
    return 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]],
        axis=-1,
    )


def _normalized_quaternions(name: str, q) -> tuple[np.ndarray, bool]:
    """Validate and normalise quaternions to (N, 4) with w ≥ 0; zero norm raises ValueError."""
    qb, single = _batched(name, q, (4,))
    norm = np.linalg.norm(qb, axis=-1, keepdims=True)
    if np.any(norm < _MIN_QUATERNION_NORM):
        bad = int(np.flatnonzero(norm[:, 0] < _MIN_QUATERNION_NORM)[0])
        where = "" if single else f"[{bad}]"
        raise ValueError(f"{name}{where} has zero norm and is not a rotation")
    qb = qb / norm
    return np.where(qb[:, :1] < 0, -qb, qb), single


def skew(v) -> np.ndarray:
    """Cross-product matrix [v]× with [v]× @ u = v × u: v (3,) -> (3, 3), or (N, 3) -> (N, 3, 3)."""
    vb, single = _batched("v", v, (3,))
    return _unbatch(_skew_batch(vb), single)


def rotvec_to_matrix(rotvec) -> np.ndarray:
    """Rotation matrix of angle-axis vectors (Rodrigues): rotvec (3,) or (N, 3) -> (3, 3) or (N, 3, 3).

    The angle is ‖rotvec‖ in radians, the axis rotvec/‖rotvec‖; R = I + A·K + B·K² with K = [rotvec]×,
    A = sin θ/θ and B = (1 − cos θ)/θ², both by Taylor series below θ = 1e-4.
    """
    r, single = _batched("rotvec", rotvec, (3,))
    theta = np.linalg.norm(r, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    # (1 − cos θ)/θ² = ½·(sin(θ/2)/(θ/2))², which has no cancellation.
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 0.5 * (np.sin(0.5 * t) / (0.5 * t)) ** 2)
    K = _skew_batch(r)
    R = np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
    return _unbatch(R, single)


def matrix_to_rotvec(R) -> np.ndarray:
    """Angle-axis vectors of rotation matrices: R (3, 3) or (N, 3, 3) -> (3,) or (N, 3), angle in [0, π].

    Stable at θ → 0 (series for θ/sin θ) and θ → π (axis from the symmetric part, sign from the skew part).
    At θ = π exactly both ±π·n describe the rotation; either may be returned.
    """
    Rb, single = _batched("R", R, (3, 3))
    s_vec = _vee_skew_part(Rb)  # sin θ · n
    sin_t = np.linalg.norm(s_vec, axis=-1)
    cos_t = np.clip(0.5 * (np.trace(Rb, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    theta = np.arctan2(sin_t, cos_t)

    # θ ≤ π/2: rotvec = θ/sin θ · (sin θ · n).
    small = theta < _SMALL_ANGLE
    t2 = theta * theta
    safe_sin = np.where(sin_t > 0.0, sin_t, 1.0)
    factor = np.where(small, 1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0, theta / safe_sin)
    out = factor[:, None] * s_vec

    # θ > π/2: (R + Rᵀ)/2 − cos θ·I = (1 − cos θ)·n·nᵀ; its largest-diagonal column is ±n, well scaled.
    wide = cos_t < 0.0
    if np.any(wide):
        Rw = Rb[wide]
        sym = 0.5 * (Rw + np.swapaxes(Rw, 1, 2)) - cos_t[wide, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(sym, axis1=1, axis2=2), axis=-1)
        axis = np.take_along_axis(sym, k[:, None, None], axis=2)[:, :, 0]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ij,ij->i", axis, s_vec[wide]) < 0.0, -1.0, 1.0)
        out[wide] = (sign * theta[wide])[:, None] * axis
    return _unbatch(out, single)


def nearest_rotation(M) -> np.ndarray:
    """The rotation nearest to M in the Frobenius norm: M (3, 3) or (N, 3, 3) -> R (3, 3) or (N, 3, 3).

    R = U·diag(1, 1, d)·Vᵀ of the SVD M = U·S·Vᵀ with d = sign det(U·Vᵀ): the orthogonal polar factor of M, or,
    when that is a reflection, the rotation that flips the axis of the smallest singular value (Umeyama 1991,
    eq. 39). Maximises tr(Rᵀ·M) over SO(3), so it also solves orthogonal Procrustes (Kabsch): M = Σ b_i·a_iᵀ gives
    the R minimising Σ‖b_i − R·a_i‖². Unique when rank M ≥ 2 and, for det M < 0, σ2 > σ3; otherwise one of the
    nearest rotations is returned. Raises ValueError for other shapes or non-finite values.
    """
    Mb, single = _batched("M", M, (3, 3))
    U, _, Vt = np.linalg.svd(Mb)
    d = np.where(np.linalg.det(U @ Vt) < 0.0, -1.0, 1.0)
    U[:, :, 2] *= d[:, None]
    return _unbatch(U @ Vt, single)


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix of Hamilton quaternions (w, x, y, z): q (4,) or (N, 4) -> (3, 3) or (N, 3, 3).

    q is normalised first; a zero quaternion raises ValueError.
    """
    qb, single = _normalized_quaternions("q", q)
    w, x, y, z = qb.T
    R = np.empty((len(qb), 3, 3))
    R[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[:, 0, 1] = 2.0 * (x * y - w * z)
    R[:, 0, 2] = 2.0 * (x * z + w * y)
    R[:, 1, 0] = 2.0 * (x * y + w * z)
    R[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[:, 1, 2] = 2.0 * (y * z - w * x)
    R[:, 2, 0] = 2.0 * (x * z - w * y)
    R[:, 2, 1] = 2.0 * (y * z + w * x)
    R[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return _unbatch(R, single)


def matrix_to_quaternion(R) -> np.ndarray:
    """Unit Hamilton quaternions (w, x, y, z) with w ≥ 0 of rotation matrices (Shepperd 1978).

    R (3, 3) or (N, 3, 3) -> (4,) or (N, 4). Of 4w², 4x², 4y², 4z² the largest is formed from the trace or a
    diagonal entry; the other three components come from sums and differences of off-diagonal pairs.
    """
    Rb, single = _batched("R", R, (3, 3))
    m = Rb
    tr = np.trace(m, axis1=1, axis2=2)
    d0, d1, d2 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    s21, s02, s10 = m[:, 2, 1] + m[:, 1, 2], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 0] + m[:, 0, 1]
    a21, a02, a10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    # Row c is 4·q_c·(w, x, y, z) for pivot component c = w, x, y, z.
    candidates = np.stack(
        [
            np.stack([1.0 + tr, a21, a02, a10], axis=-1),
            np.stack([a21, 1.0 + 2.0 * d0 - tr, s10, s02], axis=-1),
            np.stack([a02, s10, 1.0 + 2.0 * d1 - tr, s21], axis=-1),
            np.stack([a10, s02, s21, 1.0 + 2.0 * d2 - tr], axis=-1),
        ],
        axis=1,
    )
    pivot = np.argmax(np.stack([tr, d0, d1, d2], axis=-1), axis=-1)
    q = np.take_along_axis(candidates, pivot[:, None, None], axis=1)[:, 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, :1] < 0.0, -q, q)
    return _unbatch(q, single)


def rotvec_to_quaternion(rotvec) -> np.ndarray:
    """Quaternions (w, x, y, z), w ≥ 0, of angle-axis vectors: rotvec (3,) or (N, 3) -> (4,) or (N, 4)."""
    r, single = _batched("rotvec", rotvec, (3,))
    theta = np.linalg.norm(r, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    half_sinc = np.where(small, 0.5 - t2 / 48.0 + t2 * t2 / 3840.0, np.sin(0.5 * t) / t)  # sin(θ/2)/θ
    q = np.concatenate([np.cos(0.5 * theta)[:, None], half_sinc[:, None] * r], axis=-1)
    q = np.where(q[:, :1] < 0.0, -q, q)
    return _unbatch(q, single)


def quaternion_to_rotvec(q) -> np.ndarray:
    """Angle-axis vectors, angle in [0, π], of quaternions (w, x, y, z): q (4,) or (N, 4) -> (3,) or (N, 3).

    q is normalised first; a zero quaternion raises ValueError.
    """
    qb, single = _normalized_quaternions("q", q)
    w, v = qb[:, 0], qb[:, 1:]
    s = np.linalg.norm(v, axis=-1)  # sin(θ/2)
    theta = 2.0 * np.arctan2(s, w)
    small = s < _SMALL_ANGLE
    # θ/s = (2/w)·atan(u)/u with u = s/w; w ≈ 1 when s is small.
    u2 = (s / np.where(small, w, 1.0)) ** 2
    series = 2.0 / np.where(small, w, 1.0) * (1.0 - u2 / 3.0 + u2 * u2 / 5.0)
    factor = np.where(small, series, theta / np.where(small, 1.0, s))
    return _unbatch(factor[:, None] * v, single)


def compose_rotvecs(a, b) -> np.ndarray:
    """Angle-axis vector of R(a) @ R(b): a, b (3,) or (N, 3) -> (3,) if both are single, else (N, 3).

    A single item broadcasts against a batch. With a = δ this is the left update R ← exp(δ)·R.
    """
    ab, a_single = _batched("a", a, (3,))
    bb, b_single = _batched("b", b, (3,))
    _broadcast_pair("a", ab, "b", bb)
    R = rotvec_to_matrix(ab) @ rotvec_to_matrix(bb)
    return _unbatch(matrix_to_rotvec(R), a_single and b_single)


def angle_between(R1, R2):
    """Rotation angle in radians, in [0, π], of R1ᵀ·R2: R1, R2 (3, 3) or (N, 3, 3) -> float or (N,).

    Uses atan2 of the skew and symmetric parts (cosine clipped to [-1, 1]), accurate at 0 and at π.
    A single matrix broadcasts against a batch.
    """
    A, a_single = _batched("R1", R1, (3, 3))
    B, b_single = _batched("R2", R2, (3, 3))
    _broadcast_pair("R1", A, "R2", B)
    M = np.swapaxes(A, 1, 2) @ B
    sin_t = np.linalg.norm(_vee_skew_part(M), axis=-1)
    cos_t = np.clip(0.5 * (np.trace(M, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    theta = np.arctan2(sin_t, cos_t)
    return float(theta[0]) if a_single and b_single else theta


def random_rotation(rng: np.random.Generator, num: int | None = None) -> np.ndarray:
    """Rotations drawn uniformly (Haar measure) from SO(3): (3, 3), or (num, 3, 3) when ``num`` is given.

    The matrix of a normalised standard-normal quaternion (K. Shoemake, "Uniform random rotations", Graphics Gems
    III, 1992): the Gaussian is isotropic in R⁴, so its direction is uniform on S³, which covers SO(3) twice and
    evenly. Draws 4 (or num × 4) normals from ``rng``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    return quaternion_to_matrix(rng.normal(size=4 if num is None else (num, 4)))
