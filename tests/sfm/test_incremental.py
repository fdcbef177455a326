"""The incremental mapper end to end on seeded synthetic scenes with known cameras, including how it holds a
connected match graph together: relaxed retries, model merging, reasons for the images left out."""

import re
import time

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.camera.projection import img_from_cam
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.registration.evaluate import align_and_compare_poses
from raybundle.sfm.incremental import incremental_mapping
from raybundle.sfm.initialize import choose_initial_pair, rank_initial_pairs
from raybundle.sfm.merge import align_models, merge_models
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperImage, MapperState
from raybundle.sfm.tracks import build_tracks
from raybundle.sfm.triangulate import merge_coincident_points, triangulate_tracks
from raybundle.synthetic.bundle import make_problem
from raybundle.synthetic.match_graph import keypoints_and_matches


def mapper_input(num_cameras=10, num_points=1500, noise_px=0.5, seed=0, focal_prior=1.15, outliers=0.0,
                 focal=800.0):
    """A ring scene as the mapper sees it: shuffled keypoints per image and the matches between images."""
    scene = make_problem(num_cameras=num_cameras, num_points=num_points, camera_model="SIMPLE_RADIAL",
                         shared_intrinsics=True, noise_px=noise_px, min_track=3, max_track=8, seed=seed,
                         outlier_fraction=outliers, focal=focal)
    truth = scene.ground_truth
    obs = scene.problem.observations
    keypoints, matches = keypoints_and_matches(obs, truth.num_images, np.random.default_rng(seed))
    images = [MapperImage(f"view{i:02d}.png", 1, kp) for i, kp in enumerate(keypoints)]
    true_cam = truth.cameras[0]
    prior = Camera("SIMPLE_RADIAL", np.array([focal_prior * true_cam.params[0], *true_cam.params[1:3], 0.0]),
                   true_cam.width, true_cam.height)
    poses = {f"view{i:02d}.png": Rigid3(rotvec_to_matrix(truth.cam_from_world[i, :3]), truth.cam_from_world[i, 3:])
             for i in range(truth.num_images)}
    return {1: prior}, images, matches, poses, true_cam


def model_poses(rec):
    return {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}


def test_recovers_every_camera_and_the_focal_length():
    cameras, images, matches, truth, true_cam = mapper_input()
    start = time.perf_counter()
    summary = incremental_mapping(cameras, images, matches)
    elapsed = time.perf_counter() - start
    rec = summary.best
    assert len(summary.models) == 1 and rec.num_registered_images == len(images)
    assert summary.unregistered == []
    cmp = align_and_compare_poses(model_poses(rec), truth)
    assert cmp.median_rotation_error_deg < 0.1
    assert np.max(cmp.rotation_errors_deg) < 0.3
    assert abs(rec.cameras[1].params[0] / true_cam.params[0] - 1) < 0.01  # focal from a 15 % wrong prior
    assert 0.3 < rec.mean_reprojection_error < 0.8  # noise 0.5 px per coordinate: mean distance ≈ 0.63 px
    assert rec.num_points > 0.8 * 1500
    # Every step ran and was timed; the steps are timed one after another, so they add up to no more than the call.
    assert {"tracks", "initial pair", "registration", "triangulation", "local BA", "global BA",
            "filtering"} <= summary.seconds.keys()
    assert all(summary.seconds[name] > 0 for name in ("global BA", "local BA", "registration", "triangulation"))
    assert sum(summary.seconds.values()) <= elapsed
    # Each point's error is its mean reprojection error in the finished model (computed once, at the end).
    obs = rec.observations()
    err = rec.reprojection_errors(observations=obs)
    pids, rows = np.unique(obs.point_ids, return_inverse=True)
    assert len(pids) == rec.num_points
    want = np.bincount(rows, err) / np.bincount(rows)
    np.testing.assert_allclose([rec.points[p].error for p in pids.tolist()], want, rtol=1e-9)


def test_fixed_intrinsics_stay_fixed():
    cameras, images, matches, _truth, _true_cam = mapper_input(num_cameras=6, num_points=800, focal_prior=1.0)
    summary = incremental_mapping(cameras, images, matches, fixed_intrinsics=True)
    np.testing.assert_array_equal(summary.best.cameras[1].params, cameras[1].params)
    assert summary.best.num_registered_images == 6


def test_disconnected_groups_give_two_models():
    cameras, images, matches, _truth, _ = mapper_input(num_cameras=12, num_points=1500)
    # Cut the ring into two arcs of six: no matches between them.
    cut = {p: m for p, m in matches.items() if (p[0] < 6) == (p[1] < 6)}
    summary = incremental_mapping(cameras, images, cut, options=MapperOptions(min_model_size=3))
    assert len(summary.models) == 2
    sizes = sorted(m.num_registered_images for m in summary.models)
    assert sizes == [6, 6]
    names = [set(model_poses(m)) for m in summary.models]
    assert names[0].isdisjoint(names[1])


def test_no_initial_pair_gives_no_model():
    cameras, images, matches, _, _ = mapper_input(num_cameras=4, num_points=300)
    few = {p: m[:10] for p, m in matches.items()}  # below init_min_num_inliers
    summary = incremental_mapping(cameras, images, few)
    assert summary.models == [] and summary.best is None
    assert sorted(summary.unregistered) == [0, 1, 2, 3]


def test_wrong_matches_are_filtered():
    cameras, images, matches, truth, _ = mapper_input(num_cameras=8, num_points=1200, seed=3)
    rng = np.random.default_rng(0)
    noisy = {}
    for p, m in matches.items():  # 15 % of every pair's matches point at a random keypoint
        m = m.copy()
        bad = rng.random(len(m)) < 0.15
        m[bad, 1] = rng.integers(0, len(images[p[1]].keypoints), int(bad.sum()))
        noisy[p] = m
    rec = incremental_mapping(cameras, images, noisy).best
    assert rec.num_registered_images == 8
    errors = rec.reprojection_errors()
    assert np.max(errors) <= MapperOptions().max_reproj_error_px + 1e-9
    cmp = align_and_compare_poses(model_poses(rec), truth)
    assert cmp.median_rotation_error_deg < 0.2


def test_bad_options_raise():
    with pytest.raises(ValueError, match="init_tri_angles_deg"):
        MapperOptions(init_tri_angles_deg=()).check()
    with pytest.raises(ValueError, match="global_ba_ratio"):
        MapperOptions(global_ba_ratio=1.0).check()
    with pytest.raises(ValueError, match="implausible_retry_ratio"):
        MapperOptions(implausible_retry_ratio=0.5).check()
    with pytest.raises(ValueError):
        MapperOptions(loss="nonsense").check()


def test_rotation_helpers_round_trip():  # the test scene's poses come through rotvec_to_matrix
    R = rotvec_to_matrix(np.array([0.1, -0.2, 0.3]))
    np.testing.assert_allclose(matrix_to_rotvec(R), [0.1, -0.2, 0.3], atol=1e-12)

def weak_bridge(num_cameras=12, bridge=20, seed=0):
    """A ring cut into two arcs whose only link is ``bridge`` matches between the last image of the first arc and
    the first of the second: too few for the strict PnP thresholds on either side."""
    cameras, images, matches, truth, true_cam = mapper_input(num_cameras=num_cameras, num_points=1500, seed=seed)
    half = num_cameras // 2
    cut = {p: m for p, m in matches.items() if (p[0] < half) == (p[1] < half)}
    cut[(half - 1, half)] = matches[(half - 1, half)][:bridge]
    return cameras, images, cut, truth, true_cam


def test_a_weak_bridge_gives_one_model():
    # The mapper before relaxed retries and merging made two models of six images here.
    cameras, images, matches, truth, _ = weak_bridge()
    lines = []
    summary = incremental_mapping(cameras, images, matches, progress=lines.append)
    assert len(summary.models) == 1
    rec = summary.best
    assert rec.num_registered_images == len(images) and summary.unregistered == []
    cmp = align_and_compare_poses(model_poses(rec), truth)
    assert cmp.median_rotation_error_deg < 0.1
    assert np.max(cmp.rotation_errors_deg) < 0.3
    assert any("(relaxed)" in line for line in lines)
    assert any(line.startswith("merged a model") for line in lines)


def test_without_relaxed_retries_or_merging_the_bridge_splits():
    # The same scene with the second chances switched off: the split the new steps repair.
    cameras, images, matches, _, _ = weak_bridge()
    strict = MapperOptions(abs_pose_relaxed_min_num_inliers=30, abs_pose_relaxed_max_error_px=12.0,
                           abs_pose_relaxed_min_inlier_ratio=0.25, merge_min_num_inliers=10_000,
                           merge_min_num_inliers_shared_image=10_000)
    summary = incremental_mapping(cameras, images, matches, options=strict)
    assert len(summary.models) == 2


def _state_from_truth(cameras, images, tracks, truth, members, true_cam):
    state = MapperState({1: true_cam}, images, tracks)
    for i in members:
        state.rec.images[i + 1].cam_from_world = truth[images[i].name]
    triangulate_tracks(state, np.arange(tracks.num_tracks), MapperOptions())
    return state


def test_merging_recovers_the_similarity_between_two_sub_models():
    cameras, images, matches, truth, true_cam = mapper_input(num_cameras=12, num_points=1500, seed=1)
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    target = _state_from_truth(cameras, images, tracks, truth, range(0, 7), true_cam)
    source = _state_from_truth(cameras, images, tracks, truth, range(5, 12), true_cam)
    # The source lives in another frame: x_source = S⁻¹·x_target.
    S = Sim3(2.5, rotvec_to_matrix(np.array([0.3, -0.5, 1.1])), np.array([4.0, -2.0, 7.0]))
    source.rec.transform(S.inverse())
    alignment = align_models(target, source, MapperOptions())
    assert alignment is not None
    assert alignment.num_common_images == 2
    assert alignment.num_inliers >= 0.9 * alignment.num_common_points > 50
    T = alignment.target_from_source
    assert T.scale == pytest.approx(S.scale, rel=1e-3)
    angle = np.degrees(np.arccos(np.clip((np.trace(T.rotation.T @ S.rotation) - 1) / 2, -1, 1)))
    assert angle < 0.05
    np.testing.assert_allclose(T.translation, S.translation, atol=0.02 * np.linalg.norm(S.translation))
    added = merge_models(target, source, T)
    assert sorted(added) == list(range(7, 12))
    assert target.rec.num_registered_images == 12
    cmp = align_and_compare_poses(model_poses(target.rec), truth)
    assert cmp.median_rotation_error_deg < 0.05
    # Tracks seen only by the source's images became target points.
    only_source = [t for t in range(tracks.num_tracks) if source.track_point[t] >= 0
                   and set(tracks.members(t)[0].tolist()) <= set(range(7, 12))]
    assert only_source and all(target.track_point[t] >= 0 for t in only_source)


def _thin_common_points(target, source, keep: int) -> None:
    """Delete all but ``keep`` of the source's points that the target has too."""
    from raybundle.sfm.merge import common_points

    _, pb = common_points(target, source)
    for p in pb[keep:].tolist():
        source.rec.delete_point(p)
    source.forget_deleted_points()


def test_models_with_an_image_in_common_merge_on_fewer_points():
    # Two halves of a ring that share one registered image and 8 points (templeSparseRing's split, in miniature):
    # the common image pins the relative pose, so 8 agreeing points suffice; without one, 15 are asked.
    cameras, images, matches, truth, true_cam = mapper_input(num_cameras=12, num_points=1500, seed=1)
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    target = _state_from_truth(cameras, images, tracks, truth, range(0, 7), true_cam)
    source = _state_from_truth(cameras, images, tracks, truth, range(6, 12), true_cam)
    _thin_common_points(target, source, 8)
    alignment = align_models(target, source, MapperOptions())
    assert alignment is not None and alignment.num_common_images == 1
    assert alignment.num_inliers == alignment.num_common_points == 8
    assert align_models(target, source, MapperOptions(merge_min_num_inliers_shared_image=15)) is None
    apart = _state_from_truth(cameras, images, tracks, truth, range(7, 12), true_cam)
    _thin_common_points(target, apart, 8)
    from raybundle.sfm.merge import common_points

    assert common_points(target, apart)[0].size == 8
    assert align_models(target, apart, MapperOptions()) is None


def test_models_that_do_not_fit_are_not_merged():
    cameras, images, matches, truth, true_cam = mapper_input(num_cameras=12, num_points=1500, seed=1)
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    target = _state_from_truth(cameras, images, tracks, truth, range(0, 7), true_cam)
    source = _state_from_truth(cameras, images, tracks, truth, range(5, 12), true_cam)
    # Scramble the source's points: each common track now sits somewhere unrelated.
    rng = np.random.default_rng(0)
    ids = list(source.rec.points)
    for p, q in zip(ids, rng.permutation(ids), strict=True):
        source.rec.points[p].xyz = source.rec.points[q].xyz.copy() if p != q else source.rec.points[p].xyz + 5
    assert align_models(target, source, MapperOptions()) is None


def test_unregistered_images_carry_a_reason():
    cameras, images, matches, _, _ = mapper_input(num_cameras=8, num_points=1000)
    isolated, weak = 7, 6
    kept = {p: m for p, m in matches.items() if isolated not in p and weak not in p}
    kept[(5, weak)] = matches[(5, weak)][:8]  # eight matches: far too few 2D–3D correspondences
    summary = incremental_mapping(cameras, images, kept)
    assert sorted(summary.unregistered) == [weak, isolated]
    reasons = summary.unregistered_reasons
    assert set(reasons) == {weak, isolated}
    assert reasons[isolated].startswith("not connected in the match graph")
    assert reasons[weak].startswith("too few 2D–3D correspondences")
    assert summary.best.num_registered_images == 6


def _shifted(images, shift):
    """The keypoints as a camera whose principal point lies ``shift`` pixels off the centre would see them."""
    return [MapperImage(im.name, im.camera_id, im.keypoints + shift) for im in images]


def test_final_adjustment_finds_an_off_centre_principal_point():
    cameras, images, matches, truth, true_cam = mapper_input(num_cameras=10, num_points=1500, focal_prior=1.05)
    shift = np.array([12.0, -9.0])  # 1.5 % of the 1024-pixel width; the field of view is 65°
    lines = []
    summary = incremental_mapping(cameras, _shifted(images, shift), matches, progress=lines.append)
    cam = summary.best.cameras[1]
    np.testing.assert_allclose(cam.params[1:3], true_cam.params[1:3] + shift, atol=1.5)
    assert any("principal point refined" in line for line in lines)
    refined = align_and_compare_poses(model_poses(summary.best), truth).median_rotation_error_deg
    held = incremental_mapping(cameras, _shifted(images, shift), matches,
                               options=MapperOptions(final_principal_point=False)).best
    np.testing.assert_array_equal(held.cameras[1].params[1:3], cameras[1].params[1:3])
    # Held at the centre, the 12-pixel offset tilts every camera by about atan(15 / 800) ≈ 1°.
    assert refined < 0.1 < 0.5 < align_and_compare_poses(model_poses(held), truth).median_rotation_error_deg


def test_a_narrow_field_of_view_keeps_the_principal_point():
    # f = 3000 px for 1024 px: a 19° field of view, where a principal point shift looks like a rotation.
    cameras, images, matches, _, _ = mapper_input(num_cameras=8, num_points=1200, focal=3000.0, focal_prior=1.0)
    summary = incremental_mapping(cameras, _shifted(images, np.array([12.0, -9.0])), matches)
    assert summary.best.num_registered_images == 8
    np.testing.assert_array_equal(summary.best.cameras[1].params[1:3], cameras[1].params[1:3])


def test_points_of_one_scene_point_on_two_tracks_are_merged():
    scene = make_problem(num_cameras=8, num_points=800, camera_model="SIMPLE_RADIAL", shared_intrinsics=True,
                         noise_px=0.3, min_track=4, max_track=6, seed=5)
    truth, obs = scene.ground_truth, scene.problem.observations
    images = [MapperImage(f"view{i}.png", 1, obs.xy[obs.image == i]) for i in range(truth.num_images)]
    keypoint = [{int(p): k for k, p in enumerate(obs.point[obs.image == i].tolist())} for i in range(len(images))]
    views = [sorted(i for i in range(len(images)) if p in keypoint[i]) for p in range(truth.num_points)]
    # Every third scene point is matched only within the first half and within the second half of its views:
    # two tracks, with no match between them.
    split = {p for p in range(truth.num_points) if p % 3 == 0}
    rows: dict[tuple[int, int], list] = {}
    for p, seen in enumerate(views):
        groups = [seen[:len(seen) // 2], seen[len(seen) // 2:]] if p in split else [seen]
        for group in groups:
            for a in range(len(group)):
                for b in range(a + 1, len(group)):
                    i, j = group[a], group[b]
                    rows.setdefault((i, j), []).append([keypoint[i][p], keypoint[j][p]])
    matches = {pair: np.array(r) for pair, r in rows.items()}
    tracks = build_tracks([len(im.keypoints) for im in images], matches)
    state = MapperState({1: truth.cameras[0]}, images, tracks)
    for i in range(len(images)):
        state.rec.images[i + 1].cam_from_world = Rigid3(rotvec_to_matrix(truth.cam_from_world[i, :3]),
                                                        truth.cam_from_world[i, 3:])
    triangulate_tracks(state, np.arange(tracks.num_tracks), MapperOptions())
    track_of = [{tracks.of_image(i)[keypoint[i][p]] for i in views[p]} for p in range(truth.num_points)]
    both = [p for p in split if len(track_of[p]) == 2 and all(state.track_point[t] >= 0 for t in track_of[p])]
    before = state.rec.num_points
    merged = merge_coincident_points(state, MapperOptions())
    together = [p for p in both if len({int(state.track_point[t]) for t in track_of[p]}) == 1]
    assert len(together) >= 0.9 * len(both) > 100
    assert merged == len(together) == before - state.rec.num_points  # no other point was merged
    for p in together:
        pid = int(state.track_point[next(iter(track_of[p]))])
        assert sorted(state.rec.points[pid].track_image_ids.tolist()) == [i + 1 for i in views[p]]
        assert sorted(state.point_tracks[pid]) == sorted(track_of[p])


def _look_at_origin(center):
    """cam_from_world of a camera at ``center`` looking at (0, 0, 3) with y down."""
    z = np.array([0.0, 0.0, 3.0]) - center
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return Rigid3(R, -R @ center)


def test_the_initial_pair_needs_parallax_not_only_inliers():
    # Pair (0, 1) sees 400 points of one plane and 40 off it, pair (0, 2) 200 points spread in depth; both
    # baselines are wide. The mapper before this ranking took (0, 1): the most inliers in the widest angle tier.
    rng = np.random.default_rng(3)
    camera = Camera("SIMPLE_RADIAL", np.array([800.0, 511.5, 383.5, 0.0]), 1024, 768)
    plane = np.vstack([np.column_stack([rng.uniform(-1, 1, (400, 2)), np.full(400, 3.0)]),
                       np.column_stack([rng.uniform(-1, 1, (40, 2)), rng.uniform(2.0, 4.5, 40)])])
    solid = np.column_stack([rng.uniform(-1, 1, (200, 2)), rng.uniform(2.0, 4.5, 200)])
    poses = [_look_at_origin(np.zeros(3)), _look_at_origin(np.array([1.0, 0.0, 0.0])),
             _look_at_origin(np.array([-1.1, 0.2, 0.0]))]

    def project(pose, X):
        return img_from_cam(camera, pose.apply(X)).uv + rng.normal(0, 0.3, (len(X), 2))

    images = [MapperImage("a.png", 1, np.vstack([project(poses[0], plane), project(poses[0], solid)])),
              MapperImage("b.png", 1, project(poses[1], plane)), MapperImage("c.png", 1, project(poses[2], solid))]
    matches = {(0, 1): np.column_stack([np.arange(440), np.arange(440)]),
               (0, 2): np.column_stack([440 + np.arange(200), np.arange(200)])}
    calibrated = dict.fromkeys(matches, TwoViewConfiguration.CALIBRATED)
    ranked = rank_initial_pairs({1: camera}, images, matches, calibrated, set(), MapperOptions(), count=2)
    assert [(p.image1, p.image2) for p in ranked] == [(0, 2), (0, 1)]
    assert ranked[1].num_inliers > ranked[0].num_inliers  # the plane has more inliers ...
    assert ranked[1].homography_ratio > 0.85 > 0.3 > ranked[0].homography_ratio  # ... a homography explains
    assert min(p.median_angle_deg for p in ranked) >= MapperOptions().init_tri_angles_deg[0]
    chosen = choose_initial_pair({1: camera}, images, matches, calibrated, set(), MapperOptions())
    assert (chosen.image1, chosen.image2) == (0, 2)
    assert choose_initial_pair({1: camera}, images, matches, calibrated, {2}, MapperOptions()).image2 == 1


def test_pairs_beyond_the_most_matched_are_screened_for_a_wider_baseline():
    # A sequence: the neighbour (0, 1) shares 440 matches over a 0.7° baseline, the far frame (0, 2) 200 over a
    # wide one. Only (0, 1) is among the init_max_pairs = 1 pairs with most matches; the screening finds (0, 2).
    rng = np.random.default_rng(5)
    camera = Camera("SIMPLE_RADIAL", np.array([800.0, 511.5, 383.5, 0.0]), 1024, 768)
    near = np.column_stack([rng.uniform(-1, 1, (440, 2)), rng.uniform(2.0, 4.5, 440)])
    far = np.column_stack([rng.uniform(-1, 1, (200, 2)), rng.uniform(2.0, 4.5, 200)])
    poses = [_look_at_origin(np.zeros(3)), _look_at_origin(np.array([0.04, 0.0, 0.0])),
             _look_at_origin(np.array([-1.1, 0.2, 0.0]))]

    def project(pose, X):
        return img_from_cam(camera, pose.apply(X)).uv + rng.normal(0, 0.3, (len(X), 2))

    images = [MapperImage("a.png", 1, np.vstack([project(poses[0], near), project(poses[0], far)])),
              MapperImage("b.png", 1, project(poses[1], near)), MapperImage("c.png", 1, project(poses[2], far))]
    matches = {(0, 1): np.column_stack([np.arange(440), np.arange(440)]),
               (0, 2): np.column_stack([440 + np.arange(200), np.arange(200)])}
    calibrated = dict.fromkeys(matches, TwoViewConfiguration.CALIBRATED)
    screened = MapperOptions(init_max_pairs=1)
    chosen = choose_initial_pair({1: camera}, images, matches, calibrated, set(), screened)
    assert (chosen.image1, chosen.image2) == (0, 2)
    assert chosen.median_angle_deg >= screened.init_tri_angles_deg[0]
    unscreened = MapperOptions(init_max_pairs=1, init_max_screen_pairs=0)
    chosen = choose_initial_pair({1: camera}, images, matches, calibrated, set(), unscreened)
    assert (chosen.image1, chosen.image2) == (0, 1) and chosen.median_angle_deg < 1.0


def test_a_poor_first_model_makes_the_mapper_try_other_initial_pairs():
    cameras, images, matches, truth, _ = weak_bridge()
    lines = []
    eager = MapperOptions(init_accept_fraction=1.0, init_trial_time_factor=100.0, init_num_trials=20)
    summary = incremental_mapping(cameras, images, matches, options=eager, progress=lines.append)
    tried = [line for line in lines if re.match(r"initial pair \d+: the model reached only 7 of 12", line)]
    assert len(tried) >= 2
    assert len(summary.models) == 1 and summary.best.num_registered_images == 12
    assert align_and_compare_poses(model_poses(summary.best), truth).median_rotation_error_deg < 0.1
    lines.clear()
    hurried = MapperOptions(init_accept_fraction=1.0, init_trial_time_factor=0.0, init_num_trials=20)
    incremental_mapping(cameras, images, matches, options=hurried, progress=lines.append)
    assert not any(re.match(r"initial pair \d+:", line) for line in lines)


@pytest.mark.extended
def test_a_telephoto_sequence_without_a_wide_pair_registers_every_image(datasets, tmp_path):
    # CMU's hotel sequence: 51 frames through a long lens. Its 50 pairs with most matches are near frames, none
    # with a median triangulation angle above 1°; farther pairs reach 2–4°. The ladder used to stop at 2° and
    # the mapper registered nothing; then it seeded a run of tiny models from the near pairs before one grew;
    # with the screening of farther pairs the first model takes all 51, as pycolmap's does.
    from raybundle.io.images import list_images
    from raybundle.sfm.pipeline import SfmOptions, reconstruct_images

    folder = datasets / "cmu_hotel_tracked_points" / "images"
    result = reconstruct_images(list_images(folder), SfmOptions(num_workers=2), workspace=str(tmp_path))
    rec = result.mapping.best
    assert rec is not None and rec.num_registered_images == 51  # measured: 51
    assert rec.mean_reprojection_error < 1.0  # measured: 0.41 px
    assert len(result.mapping.models) == 1  # measured: 1 (4 before the screening, three of them without points)
