"""Tests for raybundle.io.database: COLMAP's database.db schema, checked both ways against pycolmap's Database."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.errors import InputError
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.io.database import MAX_IMAGE_ID, MatchDatabase, image_ids_of_pair, pair_id_of
from raybundle.scene.keypoints import Keypoints

pycolmap = pytest.importorskip("pycolmap")

REPO = Path(__file__).resolve().parents[2]


def _keypoints(n: int, seed: int) -> Keypoints:
    rng = np.random.default_rng(seed)
    d = rng.random((n, 128)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return Keypoints(rng.uniform(0, 600, (n, 2)), rng.uniform(1, 8, n), rng.uniform(0, 2 * np.pi, n), d)


def test_pair_ids_follow_colmap():
    assert pair_id_of(1, 2) == pair_id_of(2, 1) == MAX_IMAGE_ID + 2
    assert image_ids_of_pair(pair_id_of(7, 3)) == (3, 7)
    with pytest.raises(ValueError):
        pair_id_of(4, 4)


def test_pycolmap_reads_what_we_write(tmp_path):
    path = tmp_path / "database.db"
    cam = Camera("SIMPLE_RADIAL", [500.0, 399.5, 299.5, 0.01], 800, 600)
    kps = [_keypoints(50, 1), _keypoints(40, 2)]
    R = rotvec_to_matrix(np.array([0.1, -0.2, 0.05]))
    pose = Rigid3(R, np.array([0.6, 0.0, 0.8]))
    F = np.arange(9.0).reshape(3, 3) + 1
    matches = np.array([[0, 3], [5, 7], [9, 1]])
    with MatchDatabase(path) as db:
        cid = db.add_camera(cam)
        ids = [db.add_image(name, cid) for name in ("a.png", "b.png")]
        with db.transaction():
            for iid, kp in zip(ids, kps, strict=True):
                db.write_keypoints(iid, kp)
                db.write_descriptors(iid, kp.descriptors)
            # Given as (b, a): stored under (a, b) with the columns swapped and the pose inverted.
            db.write_matches(ids[1], ids[0], matches[:, ::-1])
            db.write_two_view_geometry(ids[1], ids[0], matches[:, ::-1], TwoViewConfiguration.CALIBRATED, F=F.T,
                                       cam2_from_cam1=pose.inverse())
    theirs = pycolmap.Database.open(str(path))
    try:
        pc_cam = theirs.read_camera(cid)
        assert pc_cam.model.name == "SIMPLE_RADIAL" and (pc_cam.width, pc_cam.height) == (800, 600)
        assert pc_cam.params == pytest.approx([500.0, 400.0, 300.0, 0.01])  # COLMAP's pixel centres
        assert theirs.num_images() == 2 and theirs.num_frames() == 2 and theirs.num_rigs() == 1
        for iid, kp in zip(ids, kps, strict=True):
            k = theirs.read_keypoints(iid)
            assert k[:, :2] == pytest.approx(kp.xy + 0.5, abs=1e-4)
            # COLMAP's affine shape: scale = ‖(a11, a21)‖, orientation = atan2(a21, a11).
            assert np.hypot(k[:, 2], k[:, 4]) == pytest.approx(kp.scale, rel=1e-5)
            ang = np.mod(np.arctan2(k[:, 4], k[:, 2]) - kp.orientation + np.pi, 2 * np.pi) - np.pi
            assert np.abs(ang).max() < 1e-5
            d = theirs.read_descriptors(iid)
            desc = d.data if hasattr(d, "data") else d
            assert np.asarray(desc).shape == (len(kp), 128)
        m = theirs.read_matches(ids[0], ids[1])
        assert np.array_equal(np.asarray(m), matches)
        g = theirs.read_two_view_geometry(ids[0], ids[1])
        assert int(g.config) == 2  # CALIBRATED
        assert np.array_equal(np.asarray(g.inlier_matches), matches)
        assert g.cam2_from_cam1.rotation.matrix() == pytest.approx(R, abs=1e-12)
        assert g.cam2_from_cam1.translation == pytest.approx([0.6, 0.0, 0.8])
        # F moved to COLMAP's pixels: x_c = x + 0.5, so x2ᵀ F x1 = x_c2ᵀ F_c x_c1 for any points.
        x1, x2 = np.array([10.0, 20.0, 1.0]), np.array([-3.0, 7.0, 1.0])
        shift = np.array([0.5, 0.5, 0.0])
        assert (x2 + shift) @ g.F @ (x1 + shift) == pytest.approx(x2 @ F @ x1)
    finally:
        theirs.close()


def test_we_read_what_pycolmap_writes_and_resume_reads_the_stored_pairs(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    for k in (1, 2, 3):
        (images / f"{k}.png").write_bytes((REPO / "data" / "unityhall" / f"{k}.png").read_bytes())
    path = tmp_path / "database.db"
    opts = pycolmap.FeatureExtractionOptions()
    opts.sift.max_num_features = 512
    opts.max_image_size = 400
    pycolmap.extract_features(str(path), str(images), extraction_options=opts)
    pycolmap.match_exhaustive(str(path))
    theirs = pycolmap.Database.open(str(path))
    try:
        pc_images = {im.image_id: im.name for im in theirs.read_all_images()}
        pc_kp = {i: np.asarray(theirs.read_keypoints(i)) for i in pc_images}
        pc_cam = theirs.read_camera(1)
    finally:
        theirs.close()
    with MatchDatabase(path) as db:
        assert {im.image_id: im.name for im in db.read_images()} == pc_images
        cams = db.read_cameras()
        assert cams[1].params[1:3] == pytest.approx(np.asarray(pc_cam.params)[1:3] - 0.5)
        for i, kp in pc_kp.items():
            ours = db.read_keypoints(i)
            assert ours.xy == pytest.approx(kp[:, :2] - 0.5, abs=1e-4)
            assert np.allclose(np.linalg.norm(ours.descriptors, axis=1), 1.0, atol=1e-5)
        geoms = db.read_two_view_geometries()
        assert db.stored_pairs() == set(geoms) and len(geoms) == 3
        for (i, j), g in geoms.items():
            assert i < j
            assert g.matches.max(initial=0) < max(len(pc_kp[i]), len(pc_kp[j]))
            if g.configuration is not TwoViewConfiguration.DEGENERATE and g.F is not None:
                # Inliers satisfy our F on our pixels (Sampson error of a few pixels at most).
                x1 = np.column_stack([pc_kp[i][g.matches[:, 0], :2] - 0.5, np.ones(len(g.matches))])
                x2 = np.column_stack([pc_kp[j][g.matches[:, 1], :2] - 0.5, np.ones(len(g.matches))])
                Fx1, Ftx2 = x1 @ g.F.T, x2 @ g.F
                num = np.einsum("ij,ij->i", x2, Fx1) ** 2
                sampson = num / (Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2)
                assert np.median(sampson) < 4.0


def test_a_failed_transaction_leaves_nothing(tmp_path):
    path = tmp_path / "database.db"
    with MatchDatabase(path) as db:
        cid = db.add_camera(Camera("SIMPLE_PINHOLE", [100.0, 50.0, 50.0], 100, 100))
        a, b = db.add_image("a", cid), db.add_image("b", cid)
        db.write_two_view_geometry(a, b, np.zeros((0, 2)), TwoViewConfiguration.DEGENERATE)
        with pytest.raises(RuntimeError), db.transaction():
            db.write_matches(a, b, np.array([[0, 1]]))
            raise RuntimeError("interrupted")
        assert db.read_matches() == {}
        assert db.stored_pairs() == {(a, b)}


def test_not_a_database(tmp_path):
    bad = tmp_path / "database.db"
    bad.write_text("hello, this is not sqlite at all" * 10)
    with pytest.raises(InputError, match=r"database\.db"):
        MatchDatabase(bad)
    assert sqlite3.sqlite_version  # the stdlib module the store uses
