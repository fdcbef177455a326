"""Tests of raybundle.synthetic: seeded BAL-like problems with ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.camera import CAMERA_MODELS, get_camera_model, img_from_cam
from raybundle.geometry.rotation import angle_between, rotvec_to_matrix
from raybundle.scene.bundle_problem import BundleProblem
from raybundle.synthetic.bundle import LAYOUTS, SyntheticOptions, SyntheticScene, make_problem

SMALL = {"num_cameras": 12, "num_points": 400}


def camera_points(problem: BundleProblem) -> np.ndarray:
    """(M, 3) camera-frame coordinates of every observed point."""
    obs = problem.observations
    R = rotvec_to_matrix(problem.cam_from_world[:, :3])
    t = problem.cam_from_world[:, 3:]
    return np.einsum("mij,mj->mi", R[obs.image], problem.points[obs.point]) + t[obs.image]


def projections(problem: BundleProblem) -> np.ndarray:
    """(M, 2) projections of every observed point, by raybundle.camera.img_from_cam, one image at a time."""
    obs = problem.observations
    pc = camera_points(problem)
    uv = np.full((len(obs), 2), np.nan)
    for i in range(problem.num_images):
        sel = obs.image == i
        uv[sel] = img_from_cam(problem.cameras[problem.image_camera[i]], pc[sel]).uv
    return uv


def image_bounds(problem: BundleProblem, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per observation (M, 2) lower and upper pixel bounds of its image (BAL: centred at 0)."""
    lo = np.empty((image.shape[0], 2))
    hi = np.empty_like(lo)
    for i in range(problem.num_images):
        cam = problem.cameras[problem.image_camera[i]]
        size = np.array([cam.width, cam.height], dtype=float)
        origin = -0.5 * size if get_camera_model(cam.model).colmap_id < 0 else np.array([-0.5, -0.5])
        sel = image == i
        lo[sel], hi[sel] = origin, origin + size
    return lo, hi


def test_shapes_and_counts():
    scene = make_problem(**SMALL)
    assert isinstance(scene, SyntheticScene)
    for p in (scene.problem, scene.ground_truth):
        obs = p.observations
        m = len(obs)
        assert p.num_images == 12 and p.num_points == 400 and p.num_cameras == 12
        assert p.cam_from_world.shape == (12, 6) and p.points.shape == (400, 3)
        assert obs.image.shape == obs.point.shape == (m,) and obs.xy.shape == (m, 2)
        assert np.array_equal(p.image_camera, np.arange(12))
        assert all(c.model == "BAL" and (c.width, c.height) == (1024, 768) for c in p.cameras)
    assert scene.outlier_mask.shape == (len(scene.problem.observations),)
    assert scene.outlier_mask.dtype == bool and not scene.outlier_mask.any()
    assert np.array_equal(scene.problem.observations.xy, scene.ground_truth.observations.xy)
    # The two problems share no arrays: editing one leaves the other alone.
    scene.problem.observations.xy[0] += 1.0
    assert not np.array_equal(scene.problem.observations.xy, scene.ground_truth.observations.xy)
    # No (image, point) pair is observed twice.
    obs = scene.ground_truth.observations
    assert np.unique(obs.image * 400 + obs.point).size == len(obs)


def test_options_argument_and_overrides():
    base = SyntheticOptions(num_cameras=8, num_points=100, seed=3)
    a = make_problem(base, layout="path")
    b = make_problem(SyntheticOptions(num_cameras=8, num_points=100, seed=3, layout="path"))
    assert np.array_equal(a.problem.points, b.problem.points)
    assert base.layout == "ring"  # overrides leave the options object alone


def test_same_seed_same_problem_other_seed_differs():
    a, b, c = make_problem(**SMALL, seed=5), make_problem(**SMALL, seed=5), make_problem(**SMALL, seed=6)
    for x, y in ((a.problem, b.problem), (a.ground_truth, b.ground_truth)):
        assert np.array_equal(x.cam_from_world, y.cam_from_world)
        assert np.array_equal(x.points, y.points)
        assert np.array_equal(x.observations.image, y.observations.image)
        assert np.array_equal(x.observations.point, y.observations.point)
        assert np.array_equal(x.observations.xy, y.observations.xy)
        assert all(np.array_equal(p.params, q.params) for p, q in zip(x.cameras, y.cameras, strict=True))
    assert not np.allclose(a.ground_truth.points[:50], c.ground_truth.points[:50])
    assert len(a.problem.observations) != len(c.problem.observations) or not np.array_equal(
        a.problem.observations.xy, c.problem.observations.xy
    )


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("model", sorted(CAMERA_MODELS))
def test_ground_truth_reprojects_exactly_without_noise(model, layout):
    scene = make_problem(**SMALL, camera_model=model, layout=layout, noise_px=0.0, seed=1)
    gt = scene.ground_truth
    err = np.abs(projections(gt) - gt.observations.xy)
    assert np.max(err) < 1e-9
    assert all(c.model == model for c in gt.cameras)


@pytest.mark.parametrize("model", ["BAL", "SIMPLE_RADIAL", "OPENCV"])
def test_pixel_noise_rms(model):
    scene = make_problem(num_cameras=20, num_points=3000, camera_model=model, noise_px=1.0, seed=2)
    gt = scene.ground_truth
    rms = np.sqrt(np.mean((projections(gt) - gt.observations.xy) ** 2))
    assert 0.9 < rms < 1.1
    scaled = make_problem(num_cameras=20, num_points=3000, camera_model=model, noise_px=3.0, seed=2)
    rms3 = np.sqrt(np.mean((projections(scaled.ground_truth) - scaled.ground_truth.observations.xy) ** 2))
    assert 2.7 < rms3 < 3.3


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_track_lengths_and_coverage(layout):
    scene = make_problem(num_cameras=40, num_points=4000, layout=layout, seed=4)
    obs = scene.ground_truth.observations
    lengths = np.bincount(obs.point, minlength=4000)
    assert lengths.min() >= 2 and lengths.max() <= 15
    assert 3.0 <= lengths.mean() <= 8.0
    assert np.mean(lengths <= 5) > 0.5  # most tracks are short
    assert lengths.max() >= 10  # with a tail
    per_image = np.bincount(obs.image, minlength=40)
    assert per_image.min() >= 0.2 * per_image.mean()
    # Tracks run over nearby views: along a path their image indices span little more than their length.
    if layout == "path":
        first = np.full(4000, 10**9)
        last = np.full(4000, -1)
        np.minimum.at(first, obs.point, obs.image)
        np.maximum.at(last, obs.point, obs.image)
        assert np.all(last - first + 1 <= 2 * lengths)


def test_track_bounds_respected():
    scene = make_problem(num_cameras=30, num_points=1500, min_track=4, max_track=7, seed=8)
    lengths = np.bincount(scene.ground_truth.observations.point)
    assert lengths.min() == 4 and lengths.max() == 7


def test_every_view_sees_a_point_with_few_points():
    scene = make_problem(num_cameras=60, num_points=30, layout="path", seed=9)
    assert np.bincount(scene.ground_truth.observations.image, minlength=60).min() >= 1


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("model", ["BAL", "OPENCV"])
def test_ground_truth_in_front_and_inside_image(model, layout):
    scene = make_problem(num_cameras=30, num_points=3000, camera_model=model, layout=layout, seed=3)
    gt = scene.ground_truth
    pc = camera_points(gt)
    assert np.all(pc[:, 2] > 0)
    lo, hi = image_bounds(gt, gt.observations.image)
    uv = projections(gt)
    assert np.all((uv >= lo) & (uv <= hi))
    # Points spread over the image, not bunched at its centre.
    assert np.all(np.ptp(uv, axis=0) > 0.6 * np.array([1024, 768]))
    # Depths are realistic multiples of the camera spacing (1), and the scene scale is their median.
    assert 2.0 < scene.scene_scale < 50.0
    assert np.median(pc[:, 2]) == pytest.approx(scene.scene_scale)


def test_layout_geometry():
    ring = make_problem(num_cameras=24, num_points=500, layout="ring").ground_truth
    R = rotvec_to_matrix(ring.cam_from_world[:, :3])
    centres = -np.einsum("nji,nj->ni", R, ring.cam_from_world[:, 3:])
    middle = centres.mean(axis=0)
    radii = np.linalg.norm(centres - middle, axis=1)
    assert np.std(radii) < 0.01 * np.mean(radii)
    to_middle = (middle - centres) / radii[:, None]
    assert np.all(np.einsum("ni,ni->n", R[:, 2], to_middle) > np.cos(np.radians(6)))

    path = make_problem(num_cameras=24, num_points=500, layout="path").ground_truth
    R = rotvec_to_matrix(path.cam_from_world[:, :3])
    centres = -np.einsum("nji,nj->ni", R, path.cam_from_world[:, 3:])
    travel = np.diff(centres, axis=0)
    travel /= np.linalg.norm(travel, axis=1, keepdims=True)
    # Cameras look sideways: the optical axis is square to the direction of travel.
    assert np.all(np.abs(np.einsum("ni,ni->n", R[1:, 2], travel)) < np.sin(np.radians(8)))
    # The line curves gently: the heading turns by under 45 degrees in all.
    assert np.degrees(np.arccos(np.clip(travel[0] @ travel[-1], -1, 1))) < 45


def test_outliers():
    scene = make_problem(num_cameras=20, num_points=2000, outlier_fraction=0.1, noise_px=1.0, seed=7)
    gt = scene.ground_truth
    m = len(gt.observations)
    assert scene.outlier_mask.sum() == round(0.1 * m)
    err = np.linalg.norm(projections(gt) - gt.observations.xy, axis=1)
    assert np.all(err[scene.outlier_mask] >= 20.0) and np.all(err[scene.outlier_mask] <= 100.0)
    assert np.all(err[~scene.outlier_mask] < 7.0)


def test_shared_intrinsics():
    scene = make_problem(**SMALL, shared_intrinsics=True, camera_model="SIMPLE_RADIAL")
    for p in (scene.problem, scene.ground_truth):
        assert p.num_cameras == 1 and np.all(p.image_camera == 0)
    f, cx, cy, _ = scene.ground_truth.cameras[0].params
    assert f == 800.0 and (cx, cy) == (511.5, 383.5)
    own = make_problem(**SMALL, camera_model="SIMPLE_RADIAL").ground_truth
    focals = np.array([c.params[0] for c in own.cameras])
    assert np.ptp(focals) > 0 and np.all(np.abs(focals / 800.0 - 1) <= 0.03)


def test_distortion_is_small_and_tangential_zero():
    gt = make_problem(**SMALL, camera_model="OPENCV").ground_truth
    params = np.array([c.params for c in gt.cameras])  # fx, fy, cx, cy, k1, k2, p1, p2
    corner2 = (512.0**2 + 384.0**2) / params[:, 0] ** 2
    assert np.all(np.abs(params[:, 4] * corner2) <= 0.05) and np.any(params[:, 4] != 0)
    assert np.all(params[:, 5:] == 0)


def test_perturbation_of_initial_values():
    zero = make_problem(**SMALL, rotation_noise_deg=0, translation_noise=0, point_noise=0, intrinsic_noise=0, seed=2)
    assert np.allclose(zero.problem.cam_from_world, zero.ground_truth.cam_from_world, atol=1e-12)
    assert np.array_equal(zero.problem.points, zero.ground_truth.points)

    scene = make_problem(num_cameras=200, num_points=2000, layout="path", seed=2)
    init, gt = scene.problem, scene.ground_truth
    angles = angle_between(rotvec_to_matrix(init.cam_from_world[:, :3]), rotvec_to_matrix(gt.cam_from_world[:, :3]))
    # Per-axis sigma 0.5 degrees: the angle is Maxwell distributed with RMS 0.5·sqrt(3) degrees.
    assert np.degrees(np.sqrt(np.mean(angles**2))) == pytest.approx(0.5 * np.sqrt(3), rel=0.15)
    dt = init.cam_from_world[:, 3:] - gt.cam_from_world[:, 3:]
    assert np.std(dt) == pytest.approx(0.01 * scene.scene_scale, rel=0.15)
    assert np.std(init.points - gt.points) == pytest.approx(0.01 * scene.scene_scale, rel=0.05)
    f_ratio = np.array([a.params[0] / b.params[0] for a, b in zip(init.cameras, gt.cameras, strict=True)])
    assert np.std(f_ratio - 1) == pytest.approx(0.01, rel=0.2)


@pytest.mark.parametrize(
    "overrides",
    [
        {"num_cameras": 1},
        {"num_cameras": 2.5},
        {"num_points": 0},
        {"num_cameras": 100, "num_points": 10},  # too few points for every view to see one
        {"layout": "spiral"},
        {"camera_model": "FISHEYE"},
        {"image_size": (1024,)},
        {"image_size": (0, 768)},
        {"focal": 0.0},
        {"focal": float("nan")},
        {"min_track": 1},
        {"min_track": 6, "max_track": 5},
        {"min_track": 30, "num_cameras": 20},
        {"noise_px": -1.0},
        {"rotation_noise_deg": float("inf")},
        {"outlier_fraction": 1.0},
        {"outlier_fraction": -0.1},
        {"seed": -1},
        {"shared_intrinsics": "yes"},
        {"no_such_option": 1},
    ],
)
def test_bad_options_raise(overrides):
    with pytest.raises(ValueError):
        make_problem(**overrides)


def test_check_accepts_defaults():
    SyntheticOptions().check()


def test_large_problem():
    scene = make_problem(num_cameras=1000, num_points=100_000, seed=11)
    p = scene.problem
    assert p.num_images == 1000 and p.num_points == 100_000
    assert 300_000 < p.num_observations < 800_000
    assert np.bincount(p.observations.image, minlength=1000).min() > 0
