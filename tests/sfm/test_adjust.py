"""Bundle adjustment inside the mapper: the plausibility bounds on refined intrinsics."""

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.sfm.adjust import adjust, implausible_camera
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperImage, MapperState
from raybundle.sfm.tracks import build_tracks
from raybundle.sfm.triangulate import triangulate_tracks
from raybundle.synthetic.bundle import make_problem
from raybundle.synthetic.match_graph import keypoints_and_matches


def test_implausible_camera_uses_colmaps_bounds():
    options = MapperOptions()
    assert not implausible_camera(Camera("SIMPLE_RADIAL", np.array([800.0, 320, 240, -0.2]), 640, 480), options)
    assert implausible_camera(Camera("SIMPLE_RADIAL", np.array([7000.0, 320, 240, 0.0]), 640, 480), options)
    assert implausible_camera(Camera("SIMPLE_RADIAL", np.array([60.0, 320, 240, 0.0]), 640, 480), options)
    assert implausible_camera(Camera("SIMPLE_RADIAL", np.array([800.0, 320, 240, -1.5]), 640, 480), options)
    assert implausible_camera(Camera("OPENCV", np.array([800.0, 800, 320, 240, 0, 0, 1.2, 0]), 640, 480), options)
    # No image size (a BAL camera): only the distortion bound applies.
    assert not implausible_camera(Camera("SIMPLE_RADIAL", np.array([1e6, 0, 0, 0.1])), options)


def _state(focal_prior: float, num_cameras: int = 8):
    scene = make_problem(num_cameras=num_cameras, num_points=800, camera_model="SIMPLE_RADIAL", shared_intrinsics=True,
                         noise_px=0.3, min_track=3, max_track=6, seed=4)
    truth, obs = scene.ground_truth, scene.problem.observations
    keypoints, matches = keypoints_and_matches(obs, truth.num_images)
    images = [MapperImage(f"v{i}.png", 1, kp) for i, kp in enumerate(keypoints)]
    true_cam = truth.cameras[0]
    prior = Camera("SIMPLE_RADIAL", np.array([focal_prior * true_cam.params[0], *true_cam.params[1:3], 0.0]),
                   true_cam.width, true_cam.height)
    state = MapperState({1: prior}, images, build_tracks([len(im.keypoints) for im in images], matches))
    for i in range(truth.num_images):
        pose = truth.cam_from_world[i]
        state.rec.images[i + 1].cam_from_world = Rigid3(rotvec_to_matrix(pose[:3]), pose[3:])
    triangulate_tracks(state, np.arange(state.tracks.num_tracks), MapperOptions())
    return state, true_cam


def test_a_refinement_that_leaves_the_bounds_is_redone_with_the_intrinsics_held():
    state, true_cam = _state(1.1)
    prior = state.rec.cameras[1].params.copy()
    adjust(state, MapperOptions(), None, refine_intrinsics=True, max_iterations=50)
    assert state.rec.cameras[1].params[0] == pytest.approx(true_cam.params[0], rel=0.01)
    # Bounds that the true focal length breaks: the refined camera is implausible, the adjustment is redone with
    # the prior held, and the poses and points still move.
    state, _ = _state(1.1)
    before = state.rec.images[2].cam_from_world.translation.copy()
    size = max(true_cam.width, true_cam.height)
    tight = MapperOptions(max_focal_length_ratio=0.95 * true_cam.params[0] / size)
    summary = adjust(state, tight, None, refine_intrinsics=True, max_iterations=50)
    np.testing.assert_array_equal(state.rec.cameras[1].params, prior)
    assert summary is not None and summary.final_cost < summary.initial_cost
    assert not np.allclose(state.rec.images[2].cam_from_world.translation, before)


def test_an_implausible_refinement_is_held_from_the_start_until_the_model_has_grown(monkeypatch):
    import raybundle.sfm.adjust as adjust_module

    calls = []
    solve = adjust_module.bundle_adjust
    monkeypatch.setattr(adjust_module, "bundle_adjust", lambda *a: calls.append(1) or solve(*a))
    state, true_cam = _state(1.1, num_cameras=12)
    prior = state.rec.cameras[1].params.copy()
    n = len(state.registered())
    assert n == 12
    tight = MapperOptions(max_focal_length_ratio=0.95 * true_cam.params[0] / max(true_cam.width, true_cam.height))
    adjust(state, tight, None, refine_intrinsics=True, max_iterations=50)
    assert len(calls) == 2 and state.implausible_at == {1: n}  # refined, implausible, redone with it held
    calls.clear()
    summary = adjust(state, tight, None, refine_intrinsics=True, max_iterations=50)
    assert len(calls) == 1  # held from the start: no refinement to undo
    np.testing.assert_array_equal(state.rec.cameras[1].params, prior)
    assert summary is not None and summary.final_cost <= summary.initial_cost
    # Once the model has grown by implausible_retry_ratio, the refinement is tried again.
    state.implausible_at[1] = n // 2
    calls.clear()
    adjust(state, tight, None, refine_intrinsics=True, max_iterations=50)
    assert len(calls) == 2 and state.implausible_at == {1: n}
    # A small model's implausible refinements are not remembered.
    small, _ = _state(1.1)
    adjust(small, tight, None, refine_intrinsics=True, max_iterations=50)
    assert small.implausible_at == {}


def test_a_registered_image_that_sees_no_point_stays_put_in_the_adjustments():
    # Filtering can leave a registered image without points; its pose had a variable block with no observation,
    # which the reduced camera system has no place for (an IndexError in the Schur assembly, seen on CMU's hotel
    # with retrieval pairs). The solver now holds such poses, as it holds points without observations.
    state, _ = _state(1.0)
    rec = state.rec
    lonely = rec.images[4]
    for k in np.flatnonzero(lonely.point3d_ids >= 0).tolist():
        rec.delete_observation(4, k)
    state.forget_deleted_points()
    assert not np.any(lonely.point3d_ids >= 0)
    pose = lonely.cam_from_world
    summary = adjust(state, MapperOptions(), None, refine_intrinsics=True, max_iterations=20)
    assert summary is not None and summary.final_cost <= summary.initial_cost
    assert rec.images[4].cam_from_world is pose or np.allclose(rec.images[4].cam_from_world.translation,
                                                               pose.translation)
    # And in a local adjustment.
    summary = adjust(state, MapperOptions(), [1, 2, 3], refine_intrinsics=False, max_iterations=20)
    assert summary is not None
