"""Tests for raybundle.scene.reconstruction (structure bookkeeping, reprojection errors) and its BundleProblem round
trips (raybundle.sfm.bundle_problem)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.optim.bundle import bundle_adjust
from raybundle.optim.config import BundleConfig
from raybundle.optim.options import SolverOptions
from raybundle.scene.reconstruction import BundleIndex, Image, Point3D, Reconstruction
from raybundle.sfm.bundle_problem import (
    reconstruction_from_bundle_problem,
    to_bundle_problem,
    update_from_bundle_problem,
)
from raybundle.synthetic.bundle import make_problem


def _scene(**kw):
    opts = dict(num_cameras=8, num_points=300, camera_model="SIMPLE_RADIAL", noise_px=0.5, seed=3)
    opts.update(kw)
    return make_problem(**opts)


@pytest.fixture(scope="module")
def scene():
    return _scene()


@pytest.fixture
def rec(scene) -> Reconstruction:
    return reconstruction_from_bundle_problem(scene.ground_truth)


def _tiny() -> Reconstruction:
    rec = Reconstruction()
    cid = rec.add_camera(Camera("PINHOLE", [500.0, 510.0, 320.0, 240.0], 640, 480))
    kps = np.array([[100.0, 100.0], [200.0, 150.0], [300.0, 200.0], [400.0, 250.0]])
    for j in range(3):
        rec.add_image(f"im{j}.jpg", cid, kps + j, cam_from_world=Rigid3.from_rotvec([0, 0.05 * j, 0], [-0.3 * j, 0, 0]))
    return rec


# ------------------------------------------------------------------------------------------------ data classes


def test_image_defaults_and_shapes():
    img = Image(1, "a.png", 1, np.zeros((5, 2)))
    assert img.point3d_ids.shape == (5,) and img.point3d_ids.dtype == np.int64 and np.all(img.point3d_ids == -1)
    assert not img.registered and img.num_keypoints == 5 and img.num_points3d == 0
    with pytest.raises(ValueError, match="not registered"):
        img.projection_center()
    img.cam_from_world = Rigid3.from_rotvec([0.1, 0.2, 0.3], [1.0, 2.0, 3.0])
    R = rotvec_to_matrix([0.1, 0.2, 0.3])
    np.testing.assert_allclose(img.projection_center(), -R.T @ [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="keypoints must have shape"):
        Image(2, "b.png", 1, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="point3d_ids must have shape"):
        Image(2, "b.png", 1, np.zeros((5, 2)), point3d_ids=np.zeros(4))
    with pytest.raises(TypeError, match="Rigid3"):
        Image(2, "b.png", 1, np.zeros((5, 2)), cam_from_world=np.eye(4))


def test_point3d_checks():
    p = Point3D([1.0, 2.0, 3.0], color=[10.4, 20.6, 255.0], track_image_ids=[1, 2], track_keypoints=[0, 3])
    assert p.color.dtype == np.uint8 and p.color.tolist() == [10, 21, 255]
    assert p.track() == [(1, 0), (2, 3)] and p.track_length == 2 and p.error == -1.0
    with pytest.raises(ValueError, match="xyz must have shape"):
        Point3D([1.0, 2.0])
    with pytest.raises(ValueError, match=r"color entries must lie in \[0, 255\]"):
        Point3D([1.0, 2.0, 3.0], color=[0, 0, 256])
    with pytest.raises(ValueError, match="track_keypoints must have shape"):
        Point3D([1.0, 2.0, 3.0], track_image_ids=[1, 2], track_keypoints=[0])


# --------------------------------------------------------------------------------------------- bookkeeping


def test_add_point_sets_point3d_ids_and_validates():
    rec = _tiny()
    pid = rec.add_point([0.0, 0.0, 5.0], [(1, 0), (2, 0)], color=[255, 0, 0])
    assert rec.images[1].point3d_ids[0] == pid and rec.images[2].point3d_ids[0] == pid
    assert rec.points[pid].track() == [(1, 0), (2, 0)] and rec.points[pid].color.tolist() == [255, 0, 0]
    with pytest.raises(ValueError, match="keypoint 0 of image 1 already observes point 1"):
        rec.add_point([0.0, 0.0, 5.0], [(1, 0), (3, 0)])
    assert rec.images[3].point3d_ids[0] == -1  # the failed call changed nothing
    with pytest.raises(KeyError, match="image 9 is not in the reconstruction"):
        rec.add_point([0.0, 0.0, 5.0], [(9, 0)])
    with pytest.raises(ValueError, match=r"keypoint 7 of image 1 is out of range \[0, 4\)"):
        rec.add_point([0.0, 0.0, 5.0], [(1, 7)])
    with pytest.raises(ValueError, match="names keypoint 1 of image 1 twice"):
        rec.add_point([0.0, 0.0, 5.0], [(1, 1), (1, 1)])
    with pytest.raises(ValueError, match="point 1 already exists"):
        rec.add_point([0.0, 0.0, 5.0], [(1, 2)], point_id=1)
    with pytest.raises(ValueError, match="image id must be an integer"):
        rec.add_point([0.0, 0.0, 5.0], [(1.5, 2)])


def test_add_camera_and_image_validate():
    rec = _tiny()
    assert rec.num_cameras == 1 and rec.num_images == 3 and rec.registered_image_ids() == [1, 2, 3]
    assert rec.add_camera(Camera("SIMPLE_PINHOLE", [400.0, 2.0, 3.0]), camera_id=7) == 7
    assert rec.add_camera(Camera("SIMPLE_PINHOLE", [400.0, 2.0, 3.0])) == 8
    with pytest.raises(ValueError, match="camera 7 already exists"):
        rec.add_camera(Camera("SIMPLE_PINHOLE", [400.0, 2.0, 3.0]), camera_id=7)
    with pytest.raises(TypeError, match="Camera"):
        rec.add_camera("PINHOLE")
    with pytest.raises(KeyError, match="camera 5 is not in the reconstruction"):
        rec.add_image("x.jpg", 5, np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"an image named 'im0\.jpg' already exists"):
        rec.add_image("im0.jpg", 1, np.zeros((1, 2)))
    with pytest.raises(ValueError, match="image 2 already exists"):
        rec.add_image("new.jpg", 1, np.zeros((1, 2)), image_id=2)
    iid = rec.add_image("new.jpg", 1, np.zeros((1, 2)))
    assert iid == 4 and not rec.images[iid].registered and rec.image_id_by_name("new.jpg") == 4
    assert rec.registered_image_ids() == [1, 2, 3]
    with pytest.raises(KeyError, match="no image named 'zzz'"):
        rec.image_id_by_name("zzz")
    with pytest.raises(ValueError, match="point id must be non-negative"):
        rec.point(-3)


def test_add_and_delete_observation_keep_both_sides_consistent():
    rec = _tiny()
    pid = rec.add_point([0.0, 0.0, 5.0], [(1, 0), (2, 0)])
    rec.add_observation(pid, 3, 0)
    assert rec.points[pid].track() == [(1, 0), (2, 0), (3, 0)] and rec.images[3].point3d_ids[0] == pid
    with pytest.raises(ValueError, match="already observes point"):
        rec.add_observation(pid, 3, 0)
    with pytest.raises(KeyError, match="point 99"):
        rec.add_observation(99, 3, 1)
    assert rec.num_observations == 3 and rec.mean_track_length == 3.0
    assert rec.delete_observation(2, 0) is False
    assert rec.points[pid].track() == [(1, 0), (3, 0)] and rec.images[2].point3d_ids[0] == -1
    with pytest.raises(ValueError, match="keypoint 0 of image 2 observes no 3D point"):
        rec.delete_observation(2, 0)
    # Two observations left: removing one deletes the point, as COLMAP does.
    assert rec.delete_observation(1, 0) is True
    assert pid not in rec.points and rec.images[3].point3d_ids[0] == -1 and rec.images[1].point3d_ids[0] == -1


def test_delete_merge_and_deregister():
    rec = _tiny()
    a = rec.add_point([0.0, 0.0, 4.0], [(1, 0), (2, 0)], color=[0, 0, 0])
    b = rec.add_point([0.0, 0.0, 6.0], [(3, 0), (1, 1), (2, 1), (3, 1)], color=[60, 120, 240])
    c = rec.add_point([1.0, 0.0, 6.0], [(1, 2), (2, 2)])
    assert rec.merge_points(a, b) == a and b not in rec.points
    np.testing.assert_allclose(rec.points[a].xyz, [0.0, 0.0, (2 * 4.0 + 4 * 6.0) / 6])
    assert rec.points[a].color.tolist() == [40, 80, 160]
    assert sorted(rec.points[a].track()) == [(1, 0), (1, 1), (2, 0), (2, 1), (3, 0), (3, 1)]
    assert rec.images[3].point3d_ids[1] == a and rec.images[1].point3d_ids[1] == a
    with pytest.raises(ValueError, match="with itself"):
        rec.merge_points(a, a)
    rec.delete_point(c)
    assert c not in rec.points and rec.images[1].point3d_ids[2] == -1 and rec.images[2].point3d_ids[2] == -1
    with pytest.raises(KeyError, match=f"point {c} is not in the reconstruction"):
        rec.delete_point(c)
    rec.deregister_image(1)  # image 1 observed point a twice; a keeps its 4 other observations
    assert not rec.images[1].registered and np.all(rec.images[1].point3d_ids == -1)
    assert sorted(rec.points[a].track()) == [(2, 0), (2, 1), (3, 0), (3, 1)]
    assert rec.registered_image_ids() == [2, 3]


def test_copy_is_deep(rec):
    dup = rec.copy()
    pid = next(iter(dup.points))
    dup.delete_point(pid)
    dup.images[1].cam_from_world = None
    assert pid in rec.points and rec.images[1].registered
    for i, k in rec.points[pid].track():
        assert rec.images[i].point3d_ids[k] == pid and dup.images[i].point3d_ids[k] == -1


# ------------------------------------------------------------------------------------------- vectorised passes


def test_from_bundle_problem_structure(scene, rec):
    gt = scene.ground_truth
    assert rec.num_cameras == gt.num_cameras and rec.num_images == gt.num_images
    assert rec.num_points == gt.num_points and rec.num_observations == gt.num_observations
    for pid, point in rec.points.items():
        for i, k in point.track():
            assert rec.images[i].point3d_ids[k] == pid
    total_kp = sum(img.num_keypoints for img in rec.images.values())
    assert total_kp == gt.num_observations
    assert all(np.all(img.point3d_ids >= 0) for img in rec.images.values())


def test_reprojection_errors_match_opencv(scene, rec):
    table = rec.observations()
    err = rec.reprojection_errors()
    assert err.shape == (rec.num_observations,) and table.xy.shape == (len(table), 2)
    # Independent check: cv2.projectPoints with SIMPLE_RADIAL as OpenCV's (k1, 0, 0, 0).
    ref = np.empty_like(err)
    for i, img in rec.images.items():
        rows = np.flatnonzero(table.image_ids == i)
        cam = rec.cameras[img.camera_id]
        f, cx, cy, k = cam.params
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        X = np.stack([rec.points[p].xyz for p in table.point_ids[rows]])
        rvec = cv2.Rodrigues(img.cam_from_world.rotation)[0]
        uv = cv2.projectPoints(X, rvec, img.cam_from_world.translation, K, np.array([k, 0, 0, 0.0]))[0][:, 0]
        ref[rows] = np.linalg.norm(uv - img.keypoints[table.keypoint_indices[rows]], axis=1)
    np.testing.assert_allclose(err, ref, atol=1e-6)
    # Noise 0.5 px per coordinate: the mean 2D error is 0.5·sqrt(π/2) ≈ 0.63.
    assert 0.55 < rec.mean_reprojection_error < 0.70


def test_update_point_errors_is_per_point_mean(rec):
    rec.update_point_errors()
    table, err = rec.observations(), rec.reprojection_errors()
    for pid in list(rec.points)[:50]:
        assert rec.points[pid].error == pytest.approx(err[table.point_ids == pid].mean())
    some = list(rec.points)[:3]
    rec.points[some[0]].error = -1.0
    rec.update_point_errors(some[:1])
    assert rec.points[some[0]].error > 0
    with pytest.raises(KeyError, match="point 999999"):
        rec.update_point_errors([999999])


def test_unregistered_images_are_skipped(rec):
    n_before = len(rec.observations())
    n_img1 = int(np.sum(rec.images[1].point3d_ids >= 0))
    rec.images[1].cam_from_world = None
    assert len(rec.observations()) == n_before - n_img1
    assert len(rec.observations(registered_only=False)) == n_before
    assert rec.reprojection_errors().shape == (n_before - n_img1,)
    assert 1 not in rec.camera_centers() and len(rec.camera_centers()) == rec.num_images - 1


def test_to_bundle_problem_round_trip(scene, rec):
    problem, index = to_bundle_problem(rec)
    gt = scene.ground_truth
    assert isinstance(index, BundleIndex)
    assert problem.num_images == gt.num_images and problem.num_points == gt.num_points
    assert problem.num_observations == gt.num_observations and index.keypoint_indices.shape == (gt.num_observations,)
    np.testing.assert_allclose(problem.cam_from_world, gt.cam_from_world, atol=1e-12)
    np.testing.assert_array_equal(index.image_ids, np.arange(1, gt.num_images + 1))
    np.testing.assert_allclose(problem.points, gt.points[index.point_ids - 1])
    # Same set of (image, point, xy) triples.
    def key(p, imgs, pts):
        return sorted(zip(imgs[p.observations.image].tolist(), pts[p.observations.point].tolist(),
                          np.round(p.observations.xy, 9).tolist(), strict=True))
    assert key(problem, index.image_ids, index.point_ids) == key(gt, np.arange(1, 9), np.arange(1, 301))
    assert index.image_indices([3, 1]).tolist() == [2, 0]
    assert index.point_indices(index.point_ids[[5, 2]]).tolist() == [5, 2]
    with pytest.raises(KeyError, match="image 42 is not in the bundle problem"):
        index.image_indices([42])


def test_to_bundle_problem_subset_and_bad_ids(rec):
    problem, index = to_bundle_problem(rec, image_ids=[2, 3, 4])
    assert index.image_ids.tolist() == [2, 3, 4]
    assert set(index.image_ids[problem.observations.image].tolist()) == {2, 3, 4}
    table = rec.observations()
    in_subset = np.isin(table.image_ids, [2, 3, 4])
    assert problem.num_observations == int(in_subset.sum())
    assert set(index.point_ids.tolist()) == set(table.point_ids[in_subset].tolist())
    some = list(rec.points)[:10]
    problem, index = to_bundle_problem(rec, point_ids=some)
    assert set(index.point_ids.tolist()) == set(some)
    rec.images[5].cam_from_world = None
    with pytest.raises(ValueError, match=r"image 5 .* is not registered"):
        to_bundle_problem(rec, image_ids=[4, 5])
    with pytest.raises(KeyError, match="image 77"):
        to_bundle_problem(rec, image_ids=[77])
    with pytest.raises(ValueError, match="duplicates"):
        to_bundle_problem(rec, image_ids=[2, 2])


def test_bundle_adjust_lowers_reprojection_error():
    scene = _scene(num_cameras=10, num_points=400, noise_px=0.5, seed=11)
    rec = reconstruction_from_bundle_problem(scene.problem)
    before = rec.mean_reprojection_error
    problem, index = to_bundle_problem(rec)
    summary = bundle_adjust(problem, BundleConfig(), SolverOptions(max_num_iterations=50))
    assert rec.mean_reprojection_error == pytest.approx(before)  # the problem holds copies
    update_from_bundle_problem(rec, problem, index)
    after = rec.mean_reprojection_error
    assert before > 5.0 and after < 0.7, (before, after, summary.brief_report())
    assert after == pytest.approx(summary.final_rms_px * np.sqrt(np.pi / 4), rel=0.1)
    assert all(p.error > 0 for p in rec.points.values())
    with pytest.raises(ValueError, match="problem has 10 images but the index names 9"):
        update_from_bundle_problem(rec, problem, BundleIndex(index.image_ids[:9], index.camera_ids,
                                                            index.point_ids, index.keypoint_indices))


def test_transform_keeps_projections(rec):
    sim = Sim3.from_rotvec([0.3, -0.2, 0.5], [1.0, -2.0, 0.5], scale=2.5)
    err0 = rec.reprojection_errors()
    centres0 = rec.camera_centers()
    X0 = np.stack([p.xyz for p in rec.points.values()])
    rec.transform(sim)
    np.testing.assert_allclose(rec.reprojection_errors(), err0, atol=1e-9)
    np.testing.assert_allclose(np.stack([p.xyz for p in rec.points.values()]), sim.apply(X0), atol=1e-12)
    for i, c in rec.camera_centers().items():
        np.testing.assert_allclose(c, sim.apply(centres0[i]), atol=1e-9)
    rec.transform(Rigid3.identity())
    with pytest.raises(TypeError, match="Sim3 or Rigid3"):
        rec.transform(np.eye(4))


def test_summary_and_empty():
    rec = Reconstruction()
    assert rec.num_points == 0 and rec.mean_track_length == 0.0 and rec.mean_reprojection_error == 0.0
    assert rec.reprojection_errors().shape == (0,)
    problem, index = to_bundle_problem(rec)
    assert problem.num_images == 0 and index.point_ids.shape == (0,)
    assert "0 points" in rec.summary()


def test_point_positions_in_the_order_asked(rec):
    ids = list(rec.points)
    np.testing.assert_array_equal(rec.point_positions(), np.array([rec.points[p].xyz for p in ids]))
    pick = np.array(ids[::-7], dtype=np.int64)
    got = rec.point_positions(pick)
    np.testing.assert_array_equal(got, np.array([rec.points[p].xyz for p in pick.tolist()]))
    got[0] = 1e9  # a copy: the model is untouched
    assert rec.points[int(pick[0])].xyz[0] != 1e9
    assert rec.point_positions([]).shape == (0, 3)
    with pytest.raises(KeyError, match="123456"):
        rec.point_positions([ids[0], 123456])
    with pytest.raises(TypeError):
        rec.point_positions([1.5])
