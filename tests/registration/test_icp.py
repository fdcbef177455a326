"""Tests for raybundle.registration.icp on a seeded structured scene.

Scene: a room corner inside [-1, 1]² × [0, 1] (RMS radius ≈ 0.9): a bumpy floor z = 0.15·sin 3x·cos 2y (half the
points) and two walls; 12000 target points, 2000 source points drawn from the same surfaces (not the same
points) with σ = 0.002 noise, so pairs sit ≈ 0.015 apart (the target's sample spacing). Start: 20° about a random
axis and a 0.2 offset (10 % of the scene size). Outlier runs add 600 source points (30 % of the source) in a box
above the scene, with no counterpart in the target, and trim to 0.7. Measured over seeds 0–9 (worst case):

    rigid, point_to_point: rotation ≤ 0.14°, translation ≤ 2.5e-3 (34–70 iterations; the sample spacing biases it)
    rigid, point_to_plane: rotation ≤ 0.026°, translation ≤ 3.9e-4 (5–7 iterations)
    30 % outliers, trimmed: point_to_point ≤ 0.20° / 2.8e-3; point_to_plane ≤ 0.020° / 4.5e-4
    scale 1.3 + 30 % outliers, point_to_plane: ≤ 0.027° / 1.4e-3, scale error ≤ 8.9e-4 (10–16 iterations)

The asserted bands are about twice those, and far below the 20° / 0.2 start.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import angle_between
from raybundle.registration.icp import ICP_METHODS, ICPOptions, ICPResult, estimate_normals, icp

METHODS = sorted(ICP_METHODS)
# (rotation °, translation) bands per method, about twice the worst measured case (module docstring).
BANDS = {"point_to_point": (0.4, 6e-3), "point_to_plane": (0.06, 1e-3)}


def _surface(rng, n):
    u = rng.uniform(-1, 1, (n, 2))
    k = n // 4
    x, y = u[: 2 * k].T
    floor = np.column_stack([x, y, 0.15 * np.sin(3 * x) * np.cos(2 * y)])
    a, b = u[2 * k : 3 * k].T
    wall1 = np.column_stack([a, np.ones_like(a), 0.5 * (b + 1)])
    a, b = u[3 * k :].T
    wall2 = np.column_stack([-np.ones_like(a), a, 0.5 * (b + 1)])
    return np.vstack([floor, wall1, wall2])


def _problem(seed: int, scale: float = 1.0, outliers: bool = False):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    offset = rng.normal(size=3)
    gt = Sim3.from_rotvec(math.radians(20) * axis / np.linalg.norm(axis), 0.2 * offset / np.linalg.norm(offset), scale)
    source = _surface(rng, 2000) + rng.normal(scale=0.002, size=(2000, 3))
    if outliers:
        source = np.vstack([source, rng.uniform([-1, -1, 1.5], [1, 1, 2.5], (600, 3))])
    return gt, source, gt.apply(_surface(rng, 12000))


def _errors(T: Sim3, gt: Sim3) -> tuple[float, float, float]:
    return (math.degrees(angle_between(T.rotation, gt.rotation)), float(np.linalg.norm(T.translation - gt.translation)),
            abs(T.scale / gt.scale - 1))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1])
def test_rigid_convergence_from_20_degrees(method, seed):
    gt, source, target = _problem(seed)
    res = icp(source, target, None, ICPOptions(method=method))
    assert isinstance(res, ICPResult) and res.converged, res.message
    rot, trans, _ = _errors(res.transform, gt)
    assert rot < BANDS[method][0] and trans < BANDS[method][1] and res.transform.scale == 1.0
    assert res.fitness == 1.0 and res.inlier_mask.shape == (2000,) and res.inlier_mask.all()
    assert 0.01 < res.rmse < 0.02  # the spacing of the target samples
    assert len(res.rmse_history) == res.iterations + 1 and res.rmse_history[-1] == res.rmse
    assert res.rmse_history[0] > 10 * res.rmse


@pytest.mark.parametrize("method", METHODS)
def test_trimming_handles_30_percent_non_overlapping_points(method):
    gt, source, target = _problem(2, outliers=True)
    res = icp(source, target, None, ICPOptions(method=method, trim_fraction=0.7))
    assert res.converged, res.message
    rot, trans, _ = _errors(res.transform, gt)
    assert rot < BANDS[method][0] and trans < BANDS[method][1]
    assert res.fitness == pytest.approx(0.7, abs=1e-3)
    # the kept pairs are the surface points, not the box above the scene
    assert res.inlier_mask[2000:].sum() < 20  # of the 1820 kept
    # Without the trim the floating box drags the fit away.
    untrimmed = icp(source, target, None, ICPOptions(method=method))
    assert _errors(untrimmed.transform, gt)[0] > 10 * rot


@pytest.mark.parametrize("seed", [3, 4])
def test_point_to_plane_similarity_with_outliers(seed):
    gt, source, target = _problem(seed, scale=1.3, outliers=True)
    res = icp(source, target, None, ICPOptions(with_scale=True, trim_fraction=0.7))
    assert res.converged, res.message
    rot, trans, scale = _errors(res.transform, gt)
    assert rot < 0.06 and trans < 3e-3 and scale < 2e-3


def test_point_to_point_similarity_on_shared_samples():
    """Scaled point-to-point ICP needs source and target to share samples: with independent samples the
    nearest-neighbour scale converges slowly (≈ 1 % off after 150 iterations at a true scale of 1.3). Shared
    samples, seeds 0–5: rotation ≤ 0.011°, translation ≤ 1.5e-4, scale error ≤ 7e-5 in 30–185 iterations."""
    gt, _, target = _problem(5, scale=1.3)
    rng = np.random.default_rng(5)
    shared = target[rng.choice(12000, 2000, replace=False)]
    source = gt.inverse().apply(shared) + rng.normal(scale=0.002, size=(2000, 3))
    res = icp(source, target, None, ICPOptions(method="point_to_point", with_scale=True, max_iterations=200))
    assert res.converged, res.message
    rot, trans, scale = _errors(res.transform, gt)
    assert rot < 0.02 and trans < 3e-4 and scale < 2e-4


def test_max_correspondence_distance_and_initial_transform():
    gt, source, target = _problem(4)
    near = Sim3.from_rotvec(np.radians(1.0) * np.array([0.0, 0.0, 1.0]), [0.01, 0.0, 0.0]).compose(gt)
    res = icp(source, target, Rigid3(near.rotation, near.translation),
              ICPOptions(max_correspondence_distance=0.05))
    assert res.converged and _errors(res.transform, gt)[0] < 0.05
    assert res.rmse_history[0] < 0.05  # the start already sits close: the initial transform was used
    # A gate smaller than any distance leaves no pairs: it stops and says why.
    none = icp(source, target + 5.0, None, ICPOptions(max_correspondence_distance=0.01))
    assert not none.converged and none.iterations == 0 and none.fitness == 0.0 and "pairs" in none.message


def test_max_iterations_stops_unconverged():
    _, source, target = _problem(0)
    res = icp(source, target, None, ICPOptions(method="point_to_point", max_iterations=2))
    assert not res.converged and res.iterations == 2 and "max_iterations" in res.message


def test_estimate_normals_on_a_plane_and_a_sphere():
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.uniform(-1, 1, (500, 2)), np.zeros(500)])
    n = estimate_normals(plane, k=8)
    assert n.shape == (500, 3) and np.allclose(np.abs(n[:, 2]), 1.0)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    n = estimate_normals(sphere, k=10)
    assert np.min(np.abs(np.einsum("ij,ij->i", n, sphere))) > 0.99


def test_bad_input():
    _, source, target = _problem(0)
    with pytest.raises(ValueError, match="source must have shape"):
        icp(source[:, :2], target)
    with pytest.raises(ValueError, match="at least 6"):
        icp(source[:5], target)
    bad = target.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        icp(source, bad)
    with pytest.raises(TypeError, match="initial"):
        icp(source, target, np.eye(4))
    with pytest.raises(TypeError, match="options"):
        icp(source, target, None, {"method": "point_to_point"})
    with pytest.raises(ValueError, match="k must be"):
        estimate_normals(target[:5], k=10)


@pytest.mark.parametrize(
    "options, match",
    [
        (ICPOptions(method="point_to_line"), "method"),
        (ICPOptions(trim_fraction=0.0), "trim_fraction"),
        (ICPOptions(trim_fraction=1.5), "trim_fraction"),
        (ICPOptions(max_correspondence_distance=-1.0), "max_correspondence_distance"),
        (ICPOptions(max_iterations=0), "max_iterations"),
        (ICPOptions(normal_neighbors=2), "normal_neighbors"),
        (ICPOptions(tolerance=math.nan), "tolerance"),
        (ICPOptions(with_scale=1), "with_scale"),
    ],
)
def test_bad_options(options, match):
    with pytest.raises(ValueError, match=match):
        options.check()
