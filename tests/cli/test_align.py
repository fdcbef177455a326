"""Tests for ``raybundle align``: point clouds (ICP, Umeyama, RANSAC), camera poses, outputs and bad input.

All calls go through ``raybundle.cli.main`` in-process; inputs are seeded synthetic clouds and rigs written to
tmp_path in every supported format.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

from raybundle.cli import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, SUBCOMMANDS, main
from raybundle.geometry.rigid import Rigid3, Sim3
from raybundle.geometry.rotation import angle_between
from raybundle.io.ply import read_ply, write_ply
from raybundle.io.pose_txt import write_pose_txt

GT = Sim3.from_rotvec(np.radians(10.0) * np.array([0.6, 0.0, 0.8]), [0.1, -0.05, 0.08], scale=1.2)


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["align", *(str(a) for a in argv)])
    return code, out.getvalue(), err.getvalue()


def _surface(rng, n):
    u = rng.uniform(-1, 1, (n, 2))
    k = n // 4
    x, y = u[: 2 * k].T
    a, b = u[2 * k : 3 * k].T
    c, d = u[3 * k :].T
    return np.vstack([np.column_stack([x, y, 0.15 * np.sin(3 * x) * np.cos(2 * y)]),
                      np.column_stack([a, np.ones_like(a), 0.5 * (b + 1)]),
                      np.column_stack([-np.ones_like(c), c, 0.5 * (d + 1)])])


@pytest.fixture(scope="module")
def clouds(tmp_path_factory):
    """model.ply (2000 points with colours), reference.npy (8000 points) = GT·(the same surfaces), row-aligned
    pairs as .xyz / .txt."""
    d = tmp_path_factory.mktemp("clouds")
    rng = np.random.default_rng(0)
    model = _surface(rng, 2000)
    write_ply(d / "model.ply", model, rng.integers(0, 256, (2000, 3), dtype=np.uint8))
    np.save(d / "reference.npy", GT.apply(_surface(rng, 8000)))
    np.savetxt(d / "pairs_model.xyz", model)
    np.savetxt(d / "pairs_ref.txt", GT.apply(model) + rng.normal(scale=1e-3, size=model.shape))
    return d


def _errors(T: dict) -> tuple[float, float]:
    R, s = np.array(T["rotation"]), T["scale"]
    return math.degrees(angle_between(R, GT.rotation)), abs(s / GT.scale - 1)


def test_registered():
    assert "align" in SUBCOMMANDS


@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point"])
def test_icp_points(clouds, tmp_path, method):
    code, out, err = _run([clouds / "model.ply", clouds / "reference.npy", "--icp", method, "--init", "centroid",
                           "--max-iterations", "200", "--report", tmp_path / "r.json", "-o", tmp_path / "a.ply"])
    assert code == EXIT_OK, err
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["kind"] == "points" and rep["method"] == f"icp_{method}" and rep["with_scale"]
    rot, scale = _errors(rep["transform"])
    # scaled point-to-point ICP on independent samples converges slowly (see tests/registration/test_icp.py)
    bands = {"point_to_plane": (0.05, 1e-3), "point_to_point": (0.5, 0.02)}[method]
    assert rot < bands[0] and scale < bands[1], (rot, scale)
    assert "RMS" in out and "reference_from_model" in out
    aligned = read_ply(tmp_path / "a.ply")
    T = Sim3.from_matrix(np.array(rep["transform"]["matrix"]))
    model = read_ply(clouds / "model.ply")
    assert np.allclose(aligned.points, T.apply(model.points)) and np.array_equal(aligned.colors, model.colors)


def test_icp_without_scale_is_rigid(clouds):
    code, out, _ = _run([clouds / "model.ply", clouds / "reference.npy", "--no-scale", "--json", "--init", "centroid"])
    assert code == EXIT_OK
    rep = json.loads(out)
    assert rep["transform"]["scale"] == 1.0 and not rep["with_scale"]


def test_correspondences_umeyama_and_ransac(clouds):
    code, out, _ = _run([clouds / "pairs_model.xyz", clouds / "pairs_ref.txt", "--correspondences", "--json"])
    assert code == EXIT_OK
    rep = json.loads(out)
    rot, scale = _errors(rep["transform"])
    assert rep["method"] == "umeyama" and rot < 0.01 and scale < 1e-3 and 1e-3 < rep["rms"] < 3e-3
    code, out, _ = _run([clouds / "pairs_model.xyz", clouds / "pairs_ref.txt", "--correspondences", "--json",
                         "--ransac-threshold", "0.01"])
    rep = json.loads(out)
    assert code == EXIT_OK and rep["method"] == "umeyama_ransac" and rep["num_inliers"] >= 1990


def _rig(n=10):
    poses = {}
    for i in range(n):
        a = 2 * math.pi * i / n
        c = np.array([3 * math.cos(a), 3 * math.sin(a), 0.5 * math.sin(2 * a)])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        poses[f"im{i}.jpg"] = Rigid3(R, -R @ c)
    return poses


def test_cameras(tmp_path):
    ref = _rig()
    model_from_ref = GT.inverse()
    model = {}
    for name, p in ref.items():
        R = p.rotation @ model_from_ref.rotation.T
        model[name] = Rigid3(R, -R @ model_from_ref.apply(p.inverse().translation))
    del model["im3.jpg"]
    write_pose_txt(tmp_path / "model.txt", model)
    write_pose_txt(tmp_path / "ref.txt", ref)
    code, out, err = _run([tmp_path / "model.txt", tmp_path / "ref.txt", "--report", tmp_path / "r.json",
                           "-o", tmp_path / "centres.ply"])
    assert code == EXIT_OK, err
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["kind"] == "cameras" and rep["num_registered"] == 9 and rep["num_reference_images"] == 10
    assert rep["median_rotation_error_deg"] < 1e-6 and rep["median_center_error"] < 1e-9
    assert rep["images"]["im3.jpg"]["registered"] is False
    assert rep["rotation_auc"]["5"] == pytest.approx(0.9, abs=1e-6)  # the missing image is a failure
    assert np.allclose(np.array(rep["transform"]["matrix"]), GT.matrix(), atol=1e-9)
    centres = read_ply(tmp_path / "centres.ply").points
    assert np.allclose(centres, [ref[n].inverse().translation for n in sorted(model)], atol=1e-9)
    assert "median rotation error" in out


@pytest.mark.parametrize(
    "content, name, match",
    [
        ("1 2 3\n4 5\n", "bad.xyz", "bad.xyz:2: "),
        ("im1 1 0 0 0 1 2 3\nim2 1 0 0\n", "bad.txt", "bad.txt:2: "),
        ("ply\nformat ascii 1.0\nend_header\n", "bad.ply", "bad.ply: the file has no vertex element"),
        ("1 2 3\n", "model.las", "unknown model format"),
    ],
)
def test_bad_input_names_the_file(clouds, tmp_path, content, name, match):
    (tmp_path / name).write_text(content)
    code, _, err = _run([tmp_path / name, clouds / "reference.npy"])
    assert code == EXIT_BAD_INPUT and match in err


def test_bad_combinations(clouds, tmp_path):
    write_pose_txt(tmp_path / "poses.txt", _rig())
    code, _, err = _run([tmp_path / "poses.txt", clouds / "reference.npy"])
    assert code == EXIT_BAD_INPUT and "camera poses" in err and "points" in err
    code, _, err = _run([clouds / "model.ply", clouds / "reference.npy", "--correspondences"])
    assert code == EXIT_BAD_INPUT and "row-aligned" in err and "model.ply" in err
    code, _, err = _run([tmp_path / "missing.ply", clouds / "reference.npy"])
    assert code == EXIT_BAD_INPUT and "missing.ply" in err
    code, _, err = _run([clouds / "model.ply", clouds / "reference.npy", "--trim", "0"])
    assert code == EXIT_BAD_INPUT and "--trim" in err
    np.save(tmp_path / "line.npy", np.outer(np.arange(10.0), [1, 1, 1]))
    code, _, err = _run([tmp_path / "line.npy", tmp_path / "line.npy", "--correspondences"])
    assert code == EXIT_BAD_INPUT and "collinear" in err


def test_icp_with_no_pairs_fails(clouds):
    code, _, err = _run([clouds / "model.ply", clouds / "reference.npy", "--max-distance", "1e-6"])
    assert code == EXIT_FAILURE and "ICP made no step" in err


def test_colmap_model_against_reference_poses(tmp_path):
    """A COLMAP model folder as MODEL: its cameras are aligned to a reference moved by a known Sim(3)."""
    from raybundle.io.colmap import write_model
    from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
    from raybundle.synthetic.bundle import make_problem

    scene = make_problem(num_cameras=6, num_points=200, camera_model="SIMPLE_RADIAL", seed=2)
    rec = reconstruction_from_bundle_problem(scene.ground_truth)
    write_model(rec, tmp_path / "model")
    move = Sim3.from_rotvec([0.2, -0.1, 0.3], [1.0, 2.0, -0.5], 2.5)  # reference_from_model
    model_from_ref = move.inverse()
    reference = {}
    for i in rec.registered_image_ids():
        # cam_from_ref = cam_from_model · model_from_ref, a similarity: its rigid part after dividing out the scale.
        pose = rec.images[i].cam_from_world
        t = pose.rotation @ model_from_ref.translation + pose.translation
        reference[rec.images[i].name] = Rigid3(pose.rotation @ model_from_ref.rotation, t / model_from_ref.scale)
    write_pose_txt(tmp_path / "ref.txt", reference)
    code, out, err = _run([tmp_path / "model", tmp_path / "ref.txt", "--json"])
    assert code == EXIT_OK, err
    report = json.loads(out)
    assert report["median_rotation_error_deg"] < 1e-6
    assert report["median_center_error"] < 1e-6 * move.scale
