"""Tests for raybundle.io.export and sfm.bundle_problem.write_reconstruction_bal: a reconstruction written as BAL
reads back with the same reprojections."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.io.bal import read_bal
from raybundle.io.export import to_bal_problem
from raybundle.sfm.bundle_problem import (
    reconstruction_from_bundle_problem,
    to_bundle_problem,
    write_reconstruction_bal,
)
from raybundle.synthetic.bundle import make_problem


@pytest.mark.parametrize("model", ["SIMPLE_RADIAL", "RADIAL", "SIMPLE_PINHOLE"])
def test_bal_round_trip_keeps_reprojection_errors(tmp_path, model):
    scene = make_problem(num_cameras=6, num_points=120, camera_model=model, shared_intrinsics=True, seed=7)
    rec = reconstruction_from_bundle_problem(scene.problem)
    index = write_reconstruction_bal(rec, tmp_path / "p.txt.bz2")
    back = read_bal(tmp_path / "p.txt.bz2")
    assert back.num_cameras == back.num_images == 6 and back.num_points == rec.num_points
    assert index.image_ids.tolist() == rec.registered_image_ids()
    np.testing.assert_allclose(back.points, np.stack([rec.points[p].xyz for p in index.point_ids.tolist()]))
    # Reprojection errors in the BAL problem equal ours, observation by observation.
    ours = reconstruction_from_bundle_problem(to_bundle_problem(rec)[0]).reprojection_errors()
    theirs = reconstruction_from_bundle_problem(back).reprojection_errors()
    np.testing.assert_allclose(np.sort(theirs), np.sort(ours), atol=1e-9)
    assert ours.mean() > 1.0  # a perturbed problem, so the comparison is not trivially zero


def test_bal_shapes_and_rejects_fx_ne_fy():
    scene = make_problem(num_cameras=4, num_points=40, camera_model="PINHOLE", seed=1)
    rec = reconstruction_from_bundle_problem(scene.ground_truth)
    problem, index = to_bundle_problem(rec)
    bal = to_bal_problem(problem, index.camera_ids)
    assert index.camera_ids.tolist() == [1, 2, 3, 4]
    assert [c.model for c in bal.cameras] == ["BAL"] * 4 and bal.observations.xy.shape == (
        bal.num_observations, 2)
    rec.cameras[2].params[1] *= 1.01
    problem, index = to_bundle_problem(rec)
    with pytest.raises(ValueError, match=r"camera 2 .*fx ≠ fy"):
        to_bal_problem(problem, index.camera_ids)
    with pytest.raises(ValueError, match=r"camera 1 .*fx ≠ fy"):  # unnamed: the problem's camera index
        to_bal_problem(problem)
