"""Focal lengths from a fundamental matrix when the principal points are known (self-calibration of two views).

- ``focal_lengths_bougnoux``: two different focal lengths in closed form, S. Bougnoux, "From projective to
  Euclidean space under any practical situation, a criticism of self-calibration", ICCV 1998 (see also Kanatani &
  Matsunaga, "Closed-form expression for focal lengths from the fundamental matrix", ACCV 2000). Degenerate when the
  optical axes are coplanar (intersect, or are parallel): then the principal points correspond,
  p2ᵀ·F·p1 = 0, and the formula is 0/0.
- ``focal_length_sturm``: one focal length shared by both views, P. Sturm, "On focal length calibration from two
  views", CVPR 2001: with the principal points moved to the origin, the Kruppa equations in the SVD form of
  R. Hartley, "Kruppa's equations derived from the fundamental matrix", TPAMI 1997 (Hartley & Zisserman, 2nd
  ed., ch. 19) become two linear equations and one quadratic in w = f²; the estimate is their least-squares
  common root. Unlike Bougnoux's formula it survives coplanar axes, but is degenerate when the optical axes are
  parallel or meet at a point equidistant from both centres (Sturm 2001).

Both work in coordinates centred on the principal points and divided by a nominal ``scale`` of the focal length
(default: the sum of the principal points' distances from the origin, about the image diagonal), so that the
degeneracy tests compare quantities of one order of magnitude. The registry ``FOCAL_METHODS`` names both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.rotation import skew

# Smallest (f / scale)² that Sturm's method accepts.
_MIN_W = 1e-4

__all__ = [
    "FOCAL_METHODS",
    "AutocalibrationOptions",
    "FocalLengths",
    "focal_from_fundamental",
    "focal_length_sturm",
    "focal_lengths_bougnoux",
]


@dataclass
class AutocalibrationOptions:
    """Options of the focal-length estimators.

    scale: a rough focal length in pixels used to condition the problem (None: ‖pp1‖ + ‖pp2‖, or 1 when both
        principal points are at the origin).
    coplanarity_tolerance: Bougnoux's formula refuses F when |p2ᵀ·F·p1| of the centred, scaled, unit-norm F
        (about the sine of the angle by which the optical axes miss a common plane) is below this (1e-4).
    degeneracy_tolerance: Sturm's method refuses F when all three of its Kruppa quadratics vanish to this
        relative size (1e-9), or when its least-squares root is this flat (the equations leave f free).
    """

    scale: float | None = None
    coplanarity_tolerance: float = 1e-4
    degeneracy_tolerance: float = 1e-9

    def check(self) -> None:
        """Raise ValueError for a bad option."""
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be positive, got {self.scale}")
        for name in ("coplanarity_tolerance", "degeneracy_tolerance"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


@dataclass
class FocalLengths:
    """Focal lengths f1, f2 in pixels of views 1 and 2 (equal for ``focal_length_sturm``) and the method."""

    f1: float
    f2: float
    method: str


def _centred(F, pp1, pp2, opts: AutocalibrationOptions) -> tuple[np.ndarray, float]:
    """G (3, 3), unit norm: F in coordinates centred on the principal points and divided by the scale s."""
    Fm = as_array("F", F, (3, 3))
    p1 = as_array("pp1", pp1, (2,))
    p2 = as_array("pp2", pp2, (2,))
    if not np.linalg.norm(Fm) > 0:
        raise ValueError("F must not be zero")
    s = opts.scale
    if s is None:
        s = float(np.linalg.norm(p1) + np.linalg.norm(p2)) or 1.0
    T1 = np.array([[s, 0.0, p1[0]], [0.0, s, p1[1]], [0.0, 0.0, 1.0]])
    T2 = np.array([[s, 0.0, p2[0]], [0.0, s, p2[1]], [0.0, 0.0, 1.0]])
    G = T2.T @ Fm @ T1
    return G / np.linalg.norm(G), s


def _bougnoux(G: np.ndarray) -> tuple[float, float]:
    """f1², f2² of the centred G (principal points at the origin), by Bougnoux's formula."""
    k = np.array([0.0, 0.0, 1.0])
    II = np.diag([1.0, 1.0, 0.0])
    U, _, Vt = np.linalg.svd(G)
    e1, e2 = Vt[2], U[:, 2]  # G·e1 = 0, Gᵀ·e2 = 0
    g = k @ G @ k
    f1_sq = -(k @ skew(e2) @ II @ G @ k) * g / (k @ skew(e2) @ II @ G @ II @ G.T @ k)
    f2_sq = -(k @ skew(e1) @ II @ G.T @ k) * g / (k @ skew(e1) @ II @ G.T @ II @ G @ k)
    return float(f1_sq), float(f2_sq)


def focal_lengths_bougnoux(F, pp1, pp2, options: AutocalibrationOptions | None = None) -> FocalLengths:
    """Focal lengths (pixels) of two views from F (3, 3), x2ᵀ·F·x1 = 0, and principal points pp1, pp2 (2,).

    Assumes square pixels and zero skew. Raises ValueError for bad input and DegenerateConfigurationError when the
    optical axes are (nearly) coplanar or the formula gives f² ≤ 0 (F inconsistent with such cameras, e.g. noise).
    """
    opts = AutocalibrationOptions() if options is None else options
    opts.check()
    G, s = _centred(F, pp1, pp2, opts)
    if abs(G[2, 2]) < opts.coplanarity_tolerance:
        raise DegenerateConfigurationError(
            "the optical axes are (nearly) coplanar (p2ᵀ·F·p1 ≈ 0), so F does not determine two focal lengths; "
            "use focal_length_sturm if both views share one focal length"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        f1_sq, f2_sq = _bougnoux(G)
    if not (np.isfinite(f1_sq) and np.isfinite(f2_sq) and f1_sq > 0 and f2_sq > 0):
        raise DegenerateConfigurationError(
            f"Bougnoux's formula gives no real focal length (f1² = {f1_sq * s * s:.6g}, f2² = {f2_sq * s * s:.6g} "
            "px²): F does not fit zero-skew cameras with these principal points"
        )
    return FocalLengths(float(s * np.sqrt(f1_sq)), float(s * np.sqrt(f2_sq)), "bougnoux")


def _kruppa_equations(G: np.ndarray) -> np.ndarray:
    """(3, 3) coefficients (w², w, 1) of the Kruppa equations of G for ω* = diag(w, w, 1) in both views.

    Hartley 1997 (the Kruppa equations from G = U·diag(a, b, 0)·Vᵀ, ω* the dual image of the absolute conic):
    u2ᵀωu2 / (a² v1ᵀωv1) = −u1ᵀωu2 / (a·b v1ᵀωv2) = u1ᵀωu1 / (b² v2ᵀωv2). Cross-multiplied, the two equations
    with the middle term carry the factor (w − 1): u1ᵀωu2 = (w − 1)·(u1x·u2x + u1y·u2y) because u1 ⊥ u2, and
    likewise for v1, v2. That root is spurious (ω = I makes both sides 0), so it is divided out, leaving two
    linear equations (Sturm's) and one quadratic.
    """
    U, sv, Vt = np.linalg.svd(G)
    a, b = sv[0], sv[1]
    u1, u2, v1, v2 = U[:, 0], U[:, 1], Vt[0], Vt[1]

    def form(x, y):  # xᵀ·diag(w, w, 1)·y as coefficients (w², w, 1) of a polynomial of degree 1
        return np.array([0.0, x[0] * y[0] + x[1] * y[1], x[2] * y[2]])

    cu = u1[0] * u2[0] + u1[1] * u2[1]
    cv = v1[0] * v2[0] + v1[1] * v2[1]
    uu11, uu22, vv11, vv22 = form(u1, u1), form(u2, u2), form(v1, v1), form(v2, v2)
    linear1 = a * b * cv * uu22 + a * a * cu * vv11
    linear2 = b * b * cu * vv22 + a * b * cv * uu11
    quadratic = np.convolve(uu22[1:], b * b * vv22[1:]) - np.convolve(uu11[1:], a * a * vv11[1:])
    return np.array([linear1, linear2, quadratic])


def focal_length_sturm(F, pp1, pp2, options: AutocalibrationOptions | None = None) -> FocalLengths:
    """One focal length (pixels) shared by both views from F (3, 3), x2ᵀ·F·x1 = 0, and principal points pp1, pp2 (2,).

    Minimises the sum of squares of the three Kruppa equations over w = (f / scale)² > 1e-4 (Sturm 2001); the
    equations come from the unit-norm centred F, so they are weighted alike and one that vanishes (the linear
    ones when the optical axes are coplanar) drops out by itself. Raises ValueError for bad input and
    DegenerateConfigurationError for a critical configuration (optical axes parallel or meeting at a point
    equidistant from the centres), or when no positive w fits.
    """
    opts = AutocalibrationOptions() if options is None else options
    opts.check()
    G, s = _centred(F, pp1, pp2, opts)
    Q = _kruppa_equations(G)
    size = float(np.linalg.norm(Q))
    if size < opts.degeneracy_tolerance:
        raise DegenerateConfigurationError(
            "the Kruppa equations vanish identically: the optical axes are parallel or meet at a point "
            "equidistant from both camera centres, so F does not determine the focal length"
        )
    cost = sum(np.convolve(q, q) for q in Q) / (size * size)  # quartic in w
    roots = np.roots(np.polyder(cost))
    real = np.abs(roots.imag) <= 1e-9 * np.maximum(np.abs(roots.real), 1.0)
    # w → 0 is a spurious solution of the quadratic when the axes are coplanar; f below 1% of the nominal
    # scale (a field of view near 180°) is never meant.
    w = roots[real & (roots.real > _MIN_W)].real
    if w.size == 0:
        raise DegenerateConfigurationError("the Kruppa equations have no positive solution for f² (F does not "
                                           "fit two views with one focal length and these principal points)")
    best = w[np.argmin(np.polyval(cost, w))]
    # A minimum this flat leaves f undetermined (near-critical motion).
    curvature = np.polyval(np.polyder(cost, 2), best) * best * best
    if not curvature > opts.degeneracy_tolerance:
        raise DegenerateConfigurationError(
            "the Kruppa equations barely depend on the focal length: the configuration is (nearly) critical "
            "(optical axes parallel or meeting at a point equidistant from both camera centres)"
        )
    f = float(s * np.sqrt(best))
    return FocalLengths(f, f, "sturm")


FOCAL_METHODS: dict[str, Callable[..., FocalLengths]] = {
    "bougnoux": focal_lengths_bougnoux,
    "sturm": focal_length_sturm,
}


def focal_from_fundamental(F, pp1, pp2, method: str = "bougnoux",
                           options: AutocalibrationOptions | None = None) -> FocalLengths:
    """Dispatch to the estimator named ``method`` in ``FOCAL_METHODS``: F (3, 3), pp1, pp2 (2,)."""
    try:
        estimator = FOCAL_METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(FOCAL_METHODS)}") from None
    return estimator(F, pp1, pp2, options)
