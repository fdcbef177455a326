"""Rigid (SE(3)) and similarity (Sim(3)) transforms of 3D points, named ``b_from_a``: x_b = s·R·x_a + t.

Composition follows function composition: ``c_from_b.compose(b_from_a)`` (or ``c_from_b @ b_from_a``) is
``c_from_a`` and applies ``b_from_a`` first. The 4×4 homogeneous matrix is [[s·R, t], [0, 1]]
(Hartley & Zisserman, §2.4 and §3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.geometry.rotation import rotvec_to_matrix

__all__ = ["Rigid3", "Sim3"]

# How far RᵀR may stray from I (max abs entry) and det R from +1 before R is rejected.
_ROTATION_TOL = 1e-6


def _checked_rotation(value) -> np.ndarray:
    """Validate a (3, 3) rotation matrix (orthonormal, det +1) and return a read-only float64 copy."""
    R = as_array("rotation", value, (3, 3)).copy()
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > _ROTATION_TOL:
        raise ValueError(f"rotation is not orthonormal: max |RᵀR − I| = {err:.3g} > {_ROTATION_TOL}")
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > _ROTATION_TOL:
        raise ValueError(f"rotation must have determinant +1, got {det:.6g}")
    R.flags.writeable = False
    return R


def _checked_translation(value) -> np.ndarray:
    t = as_array("translation", value, (3,)).copy()
    t.flags.writeable = False
    return t


def _checked_scale(value) -> float:
    s = float(as_array("scale", value, ()))
    if not s > 0.0:
        raise ValueError(f"scale must be positive, got {s}")
    return s


def _checked_points(points) -> np.ndarray:
    """points (3,) or (N, 3) as float64."""
    if np.ndim(points) == 1:
        return as_array("points", points, (3,))
    return as_array("points", points, (None, 3))


def _split_homogeneous(matrix) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (4, 4) homogeneous transform and return its top-left (3, 3) block and translation (3,)."""
    M = as_array("matrix", matrix, (4, 4))
    if np.max(np.abs(M[3] - [0.0, 0.0, 0.0, 1.0])) > _ROTATION_TOL:
        raise ValueError(f"matrix bottom row must be [0, 0, 0, 1], got {M[3].tolist()}")
    return M[:3, :3], M[:3, 3]


@dataclass(frozen=True, eq=False)
class Rigid3:
    """Rigid transform b_from_a: x_b = R·x_a + t. rotation (3, 3) orthonormal with det +1, translation (3,).

    Both arrays are stored as read-only float64 copies. For ``cam_from_world`` the camera centre in world
    coordinates is ``inverse().translation`` = −Rᵀt.
    """

    rotation: np.ndarray
    translation: np.ndarray

    __array_ufunc__ = None  # `T @ points` is a TypeError (use apply), not a numpy broadcasting error

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", _checked_rotation(self.rotation))
        object.__setattr__(self, "translation", _checked_translation(self.translation))

    @classmethod
    def identity(cls) -> Rigid3:
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_rotvec(cls, rotvec, translation) -> Rigid3:
        """From an angle-axis rotation rotvec (3,) and translation (3,)."""
        return cls(rotvec_to_matrix(as_array("rotvec", rotvec, (3,))), translation)

    @classmethod
    def from_matrix(cls, matrix) -> Rigid3:
        """From a homogeneous matrix (4, 4) [[R, t], [0, 1]]; raises ValueError if it is not rigid."""
        R, t = _split_homogeneous(matrix)
        return cls(R, t)

    def apply(self, points) -> np.ndarray:
        """Map points (3,) or (N, 3) from frame a to frame b; returns the same shape."""
        x = _checked_points(points)
        return x @ self.rotation.T + self.translation

    def compose(self, other: Rigid3 | Sim3) -> Rigid3 | Sim3:
        """self ∘ other (other applied first): c_from_b.compose(b_from_a) = c_from_a.

        Composing with a Sim3 returns a Sim3.
        """
        if isinstance(other, Sim3):
            return Sim3.from_rigid(self).compose(other)
        if not isinstance(other, Rigid3):
            raise TypeError(f"cannot compose Rigid3 with {type(other).__name__}")
        return Rigid3(
            self.rotation @ other.rotation,
            self.rotation @ other.translation + self.translation,
        )

    def inverse(self) -> Rigid3:
        """a_from_b: x_a = Rᵀ·(x_b − t)."""
        Rt = self.rotation.T
        return Rigid3(Rt, -(Rt @ self.translation))

    def matrix(self) -> np.ndarray:
        """Homogeneous matrix (4, 4) [[R, t], [0, 1]]."""
        M = np.eye(4)
        M[:3, :3] = self.rotation
        M[:3, 3] = self.translation
        return M

    def __matmul__(self, other):
        if not isinstance(other, Rigid3 | Sim3):
            return NotImplemented
        return self.compose(other)


@dataclass(frozen=True, eq=False)
class Sim3:
    """Similarity transform b_from_a: x_b = s·R·x_a + t.

    scale s > 0, rotation (3, 3) orthonormal with det +1, translation (3,); the arrays are stored as read-only
    float64 copies.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    __array_ufunc__ = None  # `T @ points` is a TypeError (use apply), not a numpy broadcasting error

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", _checked_scale(self.scale))
        object.__setattr__(self, "rotation", _checked_rotation(self.rotation))
        object.__setattr__(self, "translation", _checked_translation(self.translation))

    @classmethod
    def identity(cls) -> Sim3:
        """The identity transform."""
        return cls(1.0, np.eye(3), np.zeros(3))

    @classmethod
    def from_rotvec(cls, rotvec, translation, scale: float = 1.0) -> Sim3:
        """From an angle-axis rotation rotvec (3,), translation (3,) and scale (default 1)."""
        return cls(scale, rotvec_to_matrix(as_array("rotvec", rotvec, (3,))), translation)

    @classmethod
    def from_matrix(cls, matrix) -> Sim3:
        """From a homogeneous matrix (4, 4) [[s·R, t], [0, 1]]; s is the cube root of det(s·R)."""
        A, t = _split_homogeneous(matrix)
        det = float(np.linalg.det(A))
        if not det > 0.0:
            raise ValueError(f"matrix block must have positive determinant, got {det:.6g}")
        s = float(np.cbrt(det))
        return cls(s, A / s, t)

    @classmethod
    def from_rigid(cls, rigid: Rigid3, scale: float = 1.0) -> Sim3:
        """x_b = scale·R·x_a + t from a Rigid3's R and t (scale 1 gives the same transform)."""
        return cls(scale, rigid.rotation, rigid.translation)

    def apply(self, points) -> np.ndarray:
        """Map points (3,) or (N, 3) from frame a to frame b; returns the same shape."""
        x = _checked_points(points)
        return self.scale * (x @ self.rotation.T) + self.translation

    def compose(self, other: Sim3 | Rigid3) -> Sim3:
        """self ∘ other (other applied first): c_from_b.compose(b_from_a) = c_from_a. A Rigid3 has scale 1."""
        if isinstance(other, Rigid3):
            other = Sim3.from_rigid(other)
        if not isinstance(other, Sim3):
            raise TypeError(f"cannot compose Sim3 with {type(other).__name__}")
        return Sim3(
            self.scale * other.scale,
            self.rotation @ other.rotation,
            self.scale * (self.rotation @ other.translation) + self.translation,
        )

    def inverse(self) -> Sim3:
        """a_from_b: x_a = (1/s)·Rᵀ·(x_b − t)."""
        Rt = self.rotation.T
        inv_s = 1.0 / self.scale
        return Sim3(inv_s, Rt, -inv_s * (Rt @ self.translation))

    def matrix(self) -> np.ndarray:
        """Homogeneous matrix (4, 4) [[s·R, t], [0, 1]]."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.rotation
        M[:3, 3] = self.translation
        return M

    def __matmul__(self, other):
        if not isinstance(other, Rigid3 | Sim3):
            return NotImplemented
        return self.compose(other)
