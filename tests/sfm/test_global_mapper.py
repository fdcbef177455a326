"""The global mapper end to end: every image of a synthetic scene with outlier edges, and the same images as the
incremental mapper on a small real set (Unity Hall, the seed's matching files)."""

import numpy as np
import pytest

from raybundle.geometry.rotation import angle_between
from raybundle.io.calibration import read_calibration
from raybundle.io.images import list_images
from raybundle.registration.evaluate import align_and_compare_poses
from raybundle.sfm.global_mapper import GlobalMapperOptions, GlobalMappingSummary, global_mapping
from raybundle.sfm.pipeline import SfmOptions, reconstruct_from_matches
from raybundle.sfm.state import MapperImage
from raybundle.synthetic.match_graph import make_match_graph


def test_registers_every_image_of_a_synthetic_scene_with_outlier_edges():
    graph = make_match_graph(24, points_per_image=300, outlier_pair_fraction=0.1, seed=2)
    assert graph.outlier_pairs
    images = [MapperImage(f"{i:03d}.png", 1, kp) for i, kp in enumerate(graph.keypoints)]
    lines = []
    summary = global_mapping({1: graph.camera}, images, graph.matches, graph.relative_poses, progress=lines.append)
    assert isinstance(summary, GlobalMappingSummary) and len(summary.models) == 1
    rec = summary.best
    assert rec.num_registered_images == 24 and not summary.unregistered
    ids = np.array(rec.registered_image_ids())
    R_est = np.stack([rec.images[i].cam_from_world.rotation for i in ids])
    R_true = graph.true_rotations[ids - 1]
    gauge = R_true[0].T @ R_est[0]
    assert np.degrees(angle_between(R_true @ gauge, R_est)).max() < 0.2
    ra = summary.rotation_averaging
    edges = sorted(p for p in graph.relative_poses if len(graph.matches[p]) >= 30)
    flagged = {p for p, ok in zip(edges, ra.inliers.tolist(), strict=True) if not ok}
    assert graph.outlier_pairs & set(edges) <= flagged  # every outlier edge that took part was caught
    assert rec.mean_reprojection_error < 1.0  # 0.5 px noise per coordinate
    assert abs(rec.cameras[1].params[0] / 800.0 - 1.0) < 0.01
    assert any(line.startswith("global positioning") for line in lines)
    assert set(summary.seconds) >= {"rotation averaging", "global positioning", "global BA"}


def test_a_long_path_unfolds_from_the_tree_start_not_from_random_positions():
    # 120 images in a line: from random positions positioning has not unfolded the chain after 20 iterations
    # (centre errors measured 2.2 % of the path's length, at most 8.3 %); chained along the spanning tree of the
    # pairs it converges in 8 iterations to 0.09 %.
    from raybundle.registration.umeyama import umeyama
    from raybundle.sfm.global_positioning import PositioningOptions

    graph = make_match_graph(120, points_per_image=150, outlier_pair_fraction=0.05, layout="path")
    images = [MapperImage(f"{i:03d}.png", 1, kp) for i, kp in enumerate(graph.keypoints)]
    span = np.ptp(graph.true_centers, axis=0).max()
    errors = {}
    for start in ("tree", "random"):
        options = GlobalMapperOptions(initial_positions=start, ba_rounds=0,
                                      positioning=PositioningOptions(max_num_iterations=20))
        summary = global_mapping({1: graph.camera}, images, graph.matches, graph.relative_poses, options)
        ids = np.flatnonzero(summary.rotation_averaging.estimated)
        sim = umeyama(summary.positioning.centers, graph.true_centers[ids])
        mapped = sim.scale * summary.positioning.centers @ sim.rotation.T + sim.translation
        errors[start] = np.linalg.norm(mapped - graph.true_centers[ids], axis=1) / span
    assert np.max(errors["tree"]) < 0.005
    assert np.median(errors["random"]) > 5 * np.median(errors["tree"])


def test_the_global_adjustment_of_a_long_path_starts_lightly_damped():
    # The positioned cameras of a 150-image path err by long, smooth bends that the data constrain weakly.
    # Damped from Ceres's 1e4 the first adjustment took 19 iterations here (and positioning 9); from the default
    # 1e8, 9 (and 5), to the same cost.
    import re

    from raybundle.sfm.global_positioning import PositioningOptions

    graph = make_match_graph(150, points_per_image=60, outlier_pair_fraction=0.05, layout="path")
    images = [MapperImage(f"{i:03d}.png", 1, kp) for i, kp in enumerate(graph.keypoints)]
    runs = {}
    for radius in (1e4, None):
        lines: list[str] = []
        options = (GlobalMapperOptions(ba_rounds=0) if radius is None else GlobalMapperOptions(
            ba_rounds=0, ba_initial_trust_region_radius=radius,
            positioning=PositioningOptions(initial_trust_region_radius=radius)))
        summary = global_mapping({1: graph.camera}, images, graph.matches, graph.relative_poses, options,
                                 progress=lines.append)
        first = next(m for m in map(re.compile(r"global adjustment: (\d+) iterations, cost \S+ -> (\S+)").match,
                                    lines) if m)
        runs[radius] = (int(first[1]), float(first[2]), len(summary.positioning.iterations) - 1)
    (old_ba, old_cost, old_pos), (new_ba, new_cost, new_pos) = runs[1e4], runs[None]
    assert new_ba <= 12 and 1.5 * new_ba < old_ba
    assert new_pos < old_pos
    assert abs(new_cost - old_cost) <= 1e-4 * old_cost


def test_no_relative_poses_gives_no_model():
    graph = make_match_graph(6, points_per_image=100)
    images = [MapperImage(f"{i}.png", 1, kp) for i, kp in enumerate(graph.keypoints)]
    summary = global_mapping({1: graph.camera}, images, graph.matches, {})
    assert summary.models == [] and summary.unregistered == list(range(6))
    assert all("relative pose" in why for why in summary.unregistered_reasons.values())


def test_same_images_as_the_incremental_mapper_on_unity_hall(test_data, repo_data):
    matches = test_data / "wpi_rbe549_p3data_unityhall"
    folder = repo_data / "unityhall"
    K = read_calibration(str(folder / "calibration.txt"))
    poses = {}
    for mapping in ("incremental", "global"):
        result = reconstruct_from_matches(str(matches), list_images(folder), SfmOptions(mapping=mapping),
                                          calibration=K)
        rec = result.mapping.best
        poses[mapping] = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
    assert set(poses["global"]) == set(poses["incremental"]) and len(poses["global"]) == 5
    cmp = align_and_compare_poses(poses["global"], poses["incremental"])
    assert np.max(cmp.rotation_errors_deg) < 1.0  # measured: 0.31–0.39°


def test_bad_options_raise():
    with pytest.raises(ValueError):
        GlobalMapperOptions(min_track_length=1).check()
    with pytest.raises(ValueError):
        GlobalMapperOptions(max_ray_error_deg=0.0).check()
    with pytest.raises(ValueError):
        SfmOptions(mapping="hierarchical").check()
    with pytest.raises(ValueError, match="initial_positions"):
        GlobalMapperOptions(initial_positions="spiral").check()
    for radius in (0.0, -1.0, float("nan"), float("inf"), True, "1e8"):
        with pytest.raises(ValueError, match="ba_initial_trust_region_radius"):
            GlobalMapperOptions(ba_initial_trust_region_radius=radius).check()


@pytest.mark.extended
def test_temple_sparse_ring_against_ground_truth(test_data, tmp_path):
    from raybundle.io.middlebury import read_middlebury_par
    from raybundle.sfm.pipeline import reconstruct_images

    folder = test_data / "middlebury_templeSparseRing"
    truth = read_middlebury_par(folder / "templeSR_par.txt")
    result = reconstruct_images(list_images(folder), SfmOptions(mapping="global"), workspace=str(tmp_path))
    rec = result.mapping.best
    assert rec.num_registered_images == 16  # measured: 16 (the incremental mapper 16, pycolmap 13)
    poses = {rec.images[i].name: rec.images[i].cam_from_world for i in rec.registered_image_ids()}
    cmp = align_and_compare_poses(poses, {name: cam.cam_from_world for name, cam in truth.items()})
    assert cmp.median_rotation_error_deg < 1.5  # measured: 0.96° (incremental 0.79°, pycolmap 1.1°)
