"""Reading a run folder: what is found, what is marked missing, and a folder with no run in it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raybundle.errors import MissingInputError
from raybundle.io.ply import write_ply
from raybundle.report.run import load_run


def test_a_folder_without_a_run_names_what_was_looked_for(tmp_path):
    (tmp_path / "notes.json").write_text(json.dumps({"hello": 1}))  # a JSON of no stage
    with pytest.raises(MissingInputError) as err:
        load_run(tmp_path)
    message = str(err.value)
    assert str(tmp_path) in message
    for looked_for in ("report.json", "sparse/0/", "dense/fused.ply", "mesh.ply", "calibrate"):
        assert looked_for in message
    with pytest.raises(MissingInputError, match="no such folder"):
        load_run(tmp_path / "absent")


def test_the_sfm_run_is_read_and_the_later_stages_are_missing(temple_run):
    run = load_run(temple_run)
    assert run.sfm["num_images"] == 16 and run.model.num_registered_images == 16
    assert run.model.num_points == run.sfm["models"][0]["points"]
    assert run.images_dir is not None and (run.images_dir / "templeSR0001.png").is_file()
    assert set(run.missing) == {"dense", "mesh", "calibration", "nerf"}
    assert "dense/fused.ply" in run.missing["dense"]


def test_unreadable_outputs_are_reported_not_raised(temple_run):
    (temple_run / "dense").mkdir()
    (temple_run / "dense" / "fused.ply").write_bytes(b"not a ply file")
    (temple_run / "broken.json").write_text("{ not json")
    run = load_run(temple_run)
    assert run.dense is None and "unreadable" in run.missing["dense"]
    assert run.sfm is not None


def test_a_dense_cloud_alone_is_a_run(tmp_path):
    pts = np.random.default_rng(0).normal(size=(500, 3))
    (tmp_path / "dense").mkdir()
    write_ply(tmp_path / "dense" / "fused.ply", pts, np.full((500, 3), 200, np.uint8))
    run = load_run(tmp_path)
    np.testing.assert_allclose(run.dense[0], pts, atol=1e-6)
    assert run.sfm is None and run.model is None and "model" in run.missing
