"""Global positioning from rays on a seeded synthetic scene: positions up to a similarity, robustness to
outlier rays, the Jacobian against finite differences, and bad input."""

import numpy as np
import pytest

from raybundle.camera.projection import unproject
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.robust.loss import Loss
from raybundle.sfm.global_positioning import (
    PositioningOptions,
    _RayEvaluator,
    _State,
    global_positioning,
)
from raybundle.synthetic.bundle import make_problem


def ray_problem(num_cameras=12, num_points=600, noise_px=0.3, seed=0):
    scene = make_problem(num_cameras=num_cameras, num_points=num_points, camera_model="PINHOLE",
                         shared_intrinsics=True, min_track=3, noise_px=noise_px, seed=seed)
    gt = scene.ground_truth
    R = rotvec_to_matrix(gt.cam_from_world[:, :3])
    centers = -np.einsum("nji,nj->ni", R, gt.cam_from_world[:, 3:])
    obs = gt.observations
    xy = unproject(gt.cameras[0], obs.xy)
    d = np.einsum("mji,mj->mi", R[obs.image], np.column_stack([xy, np.ones(len(xy))]))
    return obs.image, obs.point, d, centers, gt.points


def similarity_errors(A, B):
    """Per-row distances after the least-squares similarity taking A onto B (Umeyama)."""
    a, b = A - A.mean(0), B - B.mean(0)
    U, S, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum(a**2)
    return np.linalg.norm(s * a @ R.T - b, axis=1)


def test_recovers_centres_and_points_from_random_starts():
    img, pt, d, centers, points = ray_problem()
    res = global_positioning(len(centers), img, pt, d / np.linalg.norm(d, axis=1, keepdims=True))
    extent = np.ptp(centers, axis=0).max()
    assert res.centers.shape == centers.shape and res.points.shape == points.shape
    assert np.all(res.centers[0] == 0.0)  # the held image
    assert np.max(similarity_errors(res.centers, centers)) < 0.01 * extent
    assert np.median(res.errors_deg) < 0.05
    assert res.final_cost < 0.01 * res.initial_cost
    assert "12 cameras" in res.brief_report()


def test_starts_from_given_centres():
    img, pt, d, centers, points = ray_problem(seed=2)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    # Centres a little off, shifted and scaled: the held image's goes to the origin, the points start where
    # their rays pass closest, and the solve needs only a few iterations.
    rng = np.random.default_rng(4)
    start = 3.0 * centers + 5.0 + rng.normal(scale=0.01, size=centers.shape)
    res = global_positioning(len(centers), img, pt, d, PositioningOptions(max_num_iterations=5),
                             initial_centers=start)
    extent = np.ptp(centers, axis=0).max()
    assert np.all(res.centers[0] == 0.0)
    assert np.max(similarity_errors(res.centers, centers)) < 0.002 * extent
    assert np.max(similarity_errors(res.points, points)) < 0.01 * extent
    with pytest.raises(ValueError, match="initial_centers"):
        global_positioning(len(centers), img, pt, d, initial_centers=start[:-1])


def test_outlier_rays_do_not_pull_the_cameras():
    img, pt, d, centers, _ = ray_problem(seed=1)
    rng = np.random.default_rng(5)
    bad = rng.random(len(d)) < 0.05
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    d[bad] = rng.normal(size=(int(bad.sum()), 3))
    res = global_positioning(len(centers), img, pt, d, PositioningOptions(seed=3))
    extent = np.ptp(centers, axis=0).max()
    assert np.median(similarity_errors(res.centers, centers)) < 0.01 * extent
    assert np.median(res.errors_deg[bad]) > 10 * np.median(res.errors_deg[~bad])


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    img = np.array([0, 1, 2, 0, 1, 2])
    pt = np.array([0, 0, 0, 1, 1, 1])
    d = rng.normal(size=(6, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ev = _RayEvaluator(3, img, pt, d, 2, 0, Loss("cauchy", 0.5))
    state = _State(rng.normal(size=(3, 3)), rng.normal(size=(2, 3)))
    lin = ev.linearize(state)
    s = np.sum(ev.residuals(state)[1] ** 2, axis=1)
    scale = np.sqrt(1.0 / (1.0 + s / 0.25))  # √ρ' of the Cauchy loss
    h = 1e-6
    for p in range(2):
        for a in range(3):
            plus, minus = _State(state.centers, state.points.copy()), _State(state.centers, state.points.copy())
            plus.points[p, a] += h
            minus.points[p, a] -= h
            fd = (ev.residuals(plus)[1] - ev.residuals(minus)[1]) / (2 * h)
            rows = pt == p
            np.testing.assert_allclose(lin.jp[rows, :, a], scale[rows, None] * fd[rows], atol=1e-6)
    for c in range(3):
        for a in range(3):
            plus, minus = _State(state.centers.copy(), state.points), _State(state.centers.copy(), state.points)
            plus.centers[c, a] += h
            minus.centers[c, a] -= h
            fd = (ev.residuals(plus)[1] - ev.residuals(minus)[1]) / (2 * h)
            rows = img == c
            np.testing.assert_allclose(lin.jc[rows, :, a], scale[rows, None] * fd[rows], atol=1e-6)
    # The residual's norm is the chordal distance between the ray and the direction to the point.
    v = state.points[pt] - state.centers[img]
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sqrt(s), np.linalg.norm(u - d, axis=1), rtol=1e-9)


def test_bad_input_raises():
    img, pt, d, centers, _ = ray_problem(num_cameras=6, num_points=100)
    with pytest.raises(ValueError):
        global_positioning(len(centers), img, pt[:-1], d)
    with pytest.raises(ValueError):
        global_positioning(2, img, pt, d)  # image indices out of range
    with pytest.raises(ValueError):
        global_positioning(len(centers), img, pt, np.zeros_like(d))
    with pytest.raises(ValueError):
        global_positioning(len(centers), img[:1], pt[:1], d[:1])  # a point seen once
    with pytest.raises(ValueError):
        PositioningOptions(loss="tukey:1").check()
    with pytest.raises(ValueError):
        PositioningOptions(max_num_iterations=-1).check()
    for radius in (0.0, float("nan"), True):
        with pytest.raises(ValueError, match="initial_trust_region_radius"):
            PositioningOptions(initial_trust_region_radius=radius).check()
