"""Tests for raybundle.sfm.match_store through the pipeline: the database a run writes, pycolmap mapping from it, and
a second run that resumes from the pairs stored (and an interrupted one)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from raybundle.features.detect import FeatureOptions
from raybundle.io.database import MatchDatabase
from raybundle.sfm.pipeline import SfmOptions, reconstruct_images

pycolmap = pytest.importorskip("pycolmap")

REPO = Path(__file__).resolve().parents[2]
OPTIONS = SfmOptions(matcher="retrieval", num_neighbors=2,
                     features=FeatureOptions(max_num_features=1024, max_image_size=480))


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("store")
    images = work / "images"
    images.mkdir()
    for k in range(1, 6):
        shutil.copyfile(REPO / "data" / "unityhall" / f"{k}.png", images / f"{k}.png")
    paths = sorted(str(p) for p in images.iterdir())
    db = work / "database.db"
    result = reconstruct_images(paths, OPTIONS, workspace=str(work / "ws"), database=str(db))
    return work, paths, db, result


def test_the_run_stores_every_selected_pair_and_reports_memory(first_run):
    _, paths, db, result = first_run
    assert result.pairs["matcher"] == "retrieval" and result.pairs["from_database"] == 0
    assert 4 <= result.pairs["selected"] <= 10  # K = 2 of 5 images: at most the 10 pairs there are
    with MatchDatabase(db) as store:
        assert [im.name for im in store.read_images()] == [Path(p).name for p in paths]
        geoms = store.read_two_view_geometries()
        assert len(geoms) == result.pairs["selected"]
        verified = [g for g in geoms.values() if len(g.matches)]
        assert len(verified) == result.match_statistics["num_pairs_verified"]
    for stage in ("features", "matching", "mapping"):
        assert 10 < result.peak_rss_mb[stage]["process"] < 8000


def test_pycolmap_maps_from_our_database(first_run, tmp_path):
    _, paths, db, result = first_run
    copy = tmp_path / "database.db"
    shutil.copyfile(db, copy)
    out = tmp_path / "sparse"
    out.mkdir()
    models = pycolmap.incremental_mapping(str(copy), str(Path(paths[0]).parent), str(out))
    assert models
    best = max(models.values(), key=lambda r: r.num_reg_images())
    assert best.num_reg_images() >= result.mapping.best.num_registered_images - 1 >= 3


def test_a_second_run_resumes_from_the_database(first_run, tmp_path):
    work, paths, db, result = first_run
    copy = tmp_path / "database.db"
    shutil.copyfile(db, copy)
    # Forget one stored pair, as an interrupted run would not have written it.
    with MatchDatabase(copy) as store:
        dropped = sorted(store.stored_pairs())[0]
        store._db.execute("DELETE FROM two_view_geometries WHERE pair_id = ?",
                          (dropped[0] * 2147483647 + dropped[1],))
    again = reconstruct_images(paths, OPTIONS, workspace=str(work / "ws"), database=str(copy))
    assert again.pairs["from_database"] == result.pairs["selected"] - 1
    assert again.match_statistics["num_pairs_verified"] == result.match_statistics["num_pairs_verified"]
    a, b = result.mapping.best, again.mapping.best
    assert a.num_registered_images == b.num_registered_images
    assert a.num_points == b.num_points
    for iid in a.registered_image_ids():
        assert np.allclose(a.images[iid].cam_from_world.rotation, b.images[iid].cam_from_world.rotation, atol=1e-6)


def test_options_reject_an_unknown_matcher():
    with pytest.raises(ValueError, match="retrieval"):
        dataclasses.replace(OPTIONS, matcher="vocabtree").check()
