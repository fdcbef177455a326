"""BundleProblem validation and BundleConfig: constant poses, intrinsics and points, and the gauge."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle import BundleConfig, BundleProblem, Camera, Gauge, Observations, SolverOptions, bundle_adjust
from raybundle.synthetic.bundle import make_problem


@pytest.fixture
def scene():
    return make_problem(num_cameras=8, num_points=300, camera_model="SIMPLE_RADIAL", seed=31)


def test_constant_poses_intrinsics_and_points_stay_put(scene):
    problem = scene.problem
    before = problem.copy()
    config = BundleConfig(constant_poses={0, 3}, constant_intrinsics={"*": ["cx", "cy"], 2: ["k"]},
                          constant_points={0, 1, 2})
    summary = bundle_adjust(problem, config, SolverOptions(max_num_iterations=20))
    assert summary.final_cost < summary.initial_cost
    np.testing.assert_array_equal(problem.cam_from_world[[0, 3]], before.cam_from_world[[0, 3]])
    assert not np.allclose(problem.cam_from_world[1], before.cam_from_world[1])
    np.testing.assert_array_equal(problem.points[:3], before.points[:3])
    assert not np.allclose(problem.points[3:], before.points[3:])
    for cam, old in zip(problem.cameras, before.cameras, strict=True):
        assert cam.params[1:3].tolist() == old.params[1:3].tolist()  # cx, cy everywhere
        assert cam.params[0] != old.params[0]  # focal refined
    assert problem.cameras[2].params[3] == before.cameras[2].params[3]
    assert problem.cameras[1].params[3] != before.cameras[1].params[3]


def test_all_intrinsics_constant(scene):
    problem = scene.problem
    before = [c.params.copy() for c in problem.cameras]
    config = BundleConfig(constant_intrinsics={"*": ["f", "cx", "cy", "k"]})
    bundle_adjust(problem, config)
    assert all(np.array_equal(c.params, b) for c, b in zip(problem.cameras, before, strict=True))


def test_fix_first_pose_gauge(scene):
    problem = scene.problem
    first = problem.cam_from_world[0].copy()
    summary = bundle_adjust(problem, BundleConfig(gauge=Gauge.FIX_FIRST_POSE))
    assert summary.converged
    np.testing.assert_array_equal(problem.cam_from_world[0], first)


@pytest.mark.parametrize(
    ("config", "match"),
    [
        (BundleConfig(constant_poses={99}), "constant_poses names image 99"),
        (BundleConfig(constant_points={-1}), "constant_points names point -1"),
        (BundleConfig(constant_intrinsics={0: ["nope"]}), "has no parameter 'nope'"),
        (BundleConfig(constant_intrinsics={"x": ["f"]}), "expected '\\*' or a camera index"),
    ],
)
def test_bad_config_is_rejected(scene, config, match):
    with pytest.raises(ValueError, match=match):
        bundle_adjust(scene.problem, config)


def tiny_problem(**changes):
    fields = dict(
        cameras=[Camera("BAL", [500.0, 0.0, 0.0])],
        image_camera=[0, 0],
        cam_from_world=np.zeros((2, 6)),
        points=np.array([[0.0, 0.0, 5.0]]),
        observations=Observations(np.array([0, 1]), np.array([0, 0]), np.zeros((2, 2))),
    )
    fields.update(changes)
    return BundleProblem(**fields)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"image_camera": [0, 1]}, r"image_camera\[1\] = 1 is out of range \[0, 1\)"),
        ({"cam_from_world": np.zeros((2, 5))}, r"cam_from_world must have shape \(2, 6\)"),
        ({"points": np.array([[0.0, np.inf, 1.0]])}, "points has a non-finite value"),
        ({"observations": Observations(np.array([0, 2]), np.array([0, 0]), np.zeros((2, 2)))},
         r"observations.image\[1\] = 2 is out of range"),
        ({"observations": Observations(np.array([0, 1]), np.array([0, 1]), np.zeros((2, 2)))},
         r"observations.point\[1\] = 1 is out of range"),
        ({"observations": Observations(np.array([0, 1]), np.array([0, 0]), np.zeros((2, 2)), np.array([1.0, 0.0]))},
         "sigma must be positive"),
    ],
)
def test_bad_problem_is_rejected(changes, match):
    with pytest.raises(ValueError, match=match):
        tiny_problem(**changes)


def test_camera_checks_parameter_count():
    with pytest.raises(ValueError, match="BAL takes 3 parameters"):
        Camera("BAL", [1.0, 2.0])
    assert tiny_problem().num_observations == 2


def test_points_without_observations_are_left_alone():
    scene = make_problem(num_cameras=6, num_points=200, seed=32)
    problem = scene.problem
    problem.points = np.vstack([problem.points, [[1.0, 2.0, 3.0]]])
    summary = bundle_adjust(problem)
    assert summary.converged
    np.testing.assert_array_equal(problem.points[-1], [1.0, 2.0, 3.0])
