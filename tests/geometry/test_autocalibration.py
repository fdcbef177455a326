"""Focal lengths from F on seeded synthetic two-view scenes: exact F, F from noise-free and noisy points,
and the critical configurations of both methods."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.autocalibration import (
    FOCAL_METHODS,
    AutocalibrationOptions,
    FocalLengths,
    focal_from_fundamental,
    focal_length_sturm,
    focal_lengths_bougnoux,
)
from raybundle.geometry.epipolar import fundamental_8point
from raybundle.geometry.rotation import skew

PP1, PP2 = np.array([320.0, 240.0]), np.array([330.0, 236.0])


def _K(f, pp):
    return np.array([[f, 0.0, pp[0]], [0.0, f, pp[1]], [0.0, 0.0, 1.0]])


def _look_at(centre, target, up=(0.0, -1.0, 0.0)):
    """cam_from_world rotation of a camera at ``centre`` whose optical axis passes through ``target``."""
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _scene(f1, f2, c2, target2, seed, n=200):
    """Camera 1 at the origin looking along +z; camera 2 at c2 looking at target2. Returns F, x1, x2."""
    R2 = _look_at(np.asarray(c2, float), np.asarray(target2, float))
    t2 = -R2 @ np.asarray(c2, float)
    F = np.linalg.inv(_K(f2, PP2)).T @ skew(t2) @ R2 @ np.linalg.inv(_K(f1, PP1))
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(4.0, 7.0, n)])
    x1h = X @ _K(f1, PP1).T
    x2h = (X @ R2.T + t2) @ _K(f2, PP2).T
    return F / np.linalg.norm(F), x1h[:, :2] / x1h[:, 2:], x2h[:, :2] / x2h[:, 2:]


# Camera 2 one unit to the side and half a unit up, looking at a point off camera 1's axis: the axes are skew.
GENERAL = dict(c2=[1.0, -0.5, 0.2], target2=[-0.4, 0.6, 5.0])


def test_bougnoux_exact_F():
    F, _, _ = _scene(800.0, 1100.0, **GENERAL, seed=0)
    res = focal_lengths_bougnoux(F, PP1, PP2)
    assert isinstance(res, FocalLengths) and res.method == "bougnoux"
    assert res.f1 == pytest.approx(800.0, rel=1e-9) and res.f2 == pytest.approx(1100.0, rel=1e-9)


def test_sturm_exact_F():
    F, _, _ = _scene(900.0, 900.0, **GENERAL, seed=0)
    res = focal_length_sturm(F, PP1, PP2)
    assert res.method == "sturm" and res.f1 == res.f2
    assert res.f1 == pytest.approx(900.0, rel=1e-9)


def test_from_noise_free_points():
    _, x1, x2 = _scene(800.0, 1100.0, **GENERAL, seed=1)
    res = focal_lengths_bougnoux(fundamental_8point(x1, x2), PP1, PP2)
    assert res.f1 == pytest.approx(800.0, rel=1e-6) and res.f2 == pytest.approx(1100.0, rel=1e-6)
    _, x1, x2 = _scene(900.0, 900.0, **GENERAL, seed=1)
    assert focal_length_sturm(fundamental_8point(x1, x2), PP1, PP2).f1 == pytest.approx(900.0, rel=1e-6)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_from_noisy_points(seed):
    rng = np.random.default_rng(seed)
    _, x1, x2 = _scene(800.0, 1100.0, **GENERAL, seed=seed, n=400)
    n1, n2 = x1 + rng.normal(0, 0.3, x1.shape), x2 + rng.normal(0, 0.3, x2.shape)
    res = focal_lengths_bougnoux(fundamental_8point(n1, n2), PP1, PP2)
    assert abs(res.f1 / 800.0 - 1) < 0.025 and abs(res.f2 / 1100.0 - 1) < 0.025, res
    _, x1, x2 = _scene(900.0, 900.0, **GENERAL, seed=seed, n=400)
    n1, n2 = x1 + rng.normal(0, 0.3, x1.shape), x2 + rng.normal(0, 0.3, x2.shape)
    f = focal_length_sturm(fundamental_8point(n1, n2), PP1, PP2).f1
    assert abs(f / 900.0 - 1) < 0.025, f


def test_coplanar_axes():
    # Both optical axes meet at (0, 0, 5): coplanar. Bougnoux's formula is 0/0; Sturm's method still works, since
    # the meeting point is not equidistant from the centres.
    F, _, _ = _scene(900.0, 900.0, c2=[1.0, 0.0, 0.5], target2=[0.0, 0.0, 5.0], seed=0)
    with pytest.raises(DegenerateConfigurationError, match="coplanar"):
        focal_lengths_bougnoux(F, PP1, PP2)
    assert focal_length_sturm(F, PP1, PP2).f1 == pytest.approx(900.0, rel=1e-6)


@pytest.mark.parametrize("geometry", [dict(c2=[1.0, 0.2, 0.0], target2=[1.0, 0.2, 5.0]),
                                      dict(c2=[3.0, 0.0, 1.0], target2=[0.0, 0.0, 5.0])],
                         ids=["parallel_axes", "axes_meet_equidistant"])
def test_critical_configurations(geometry):
    # Parallel axes (a sideways translation), and axes meeting at (0, 0, 5), 5 from both centres (symmetric
    # vergence): critical for the equal-focal method too, and coplanar axes for Bougnoux's formula.
    F, _, _ = _scene(900.0, 900.0, **geometry, seed=0)
    with pytest.raises(DegenerateConfigurationError, match="parallel or meet"):
        focal_length_sturm(F, PP1, PP2)
    with pytest.raises(DegenerateConfigurationError, match="coplanar"):
        focal_lengths_bougnoux(F, PP1, PP2)


def test_registry_and_bad_input():
    F, _, _ = _scene(800.0, 1100.0, **GENERAL, seed=0)
    assert set(FOCAL_METHODS) == {"bougnoux", "sturm"}
    assert focal_from_fundamental(F, PP1, PP2, "bougnoux").f2 == pytest.approx(1100.0, rel=1e-9)
    with pytest.raises(ValueError, match="unknown method"):
        focal_from_fundamental(F, PP1, PP2, "kruppa")
    with pytest.raises(ValueError, match="F must have shape"):
        focal_lengths_bougnoux(F[:2], PP1, PP2)
    with pytest.raises(ValueError, match="pp2 must have shape"):
        focal_length_sturm(F, PP1, [1.0, 2.0, 3.0])
    bad = F.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        focal_lengths_bougnoux(bad, PP1, PP2)
    with pytest.raises(ValueError, match="zero"):
        focal_length_sturm(np.zeros((3, 3)), PP1, PP2)
    with pytest.raises(ValueError, match="scale"):
        focal_lengths_bougnoux(F, PP1, PP2, AutocalibrationOptions(scale=-1.0))
    # The same F with wrong principal points no longer fits zero-skew cameras with real focal lengths,
    # or gives other focal lengths: it never silently returns the true ones.
    try:
        wrong = focal_lengths_bougnoux(F, PP1 + 150.0, PP2 - 150.0)
        assert abs(wrong.f1 - 800.0) > 1.0
    except DegenerateConfigurationError:
        pass
