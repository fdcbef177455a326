"""``raybundle mesh`` on a small synthetic dense workspace (fused.ply, fused.ply.vis, sparse/), and its bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raybundle.camera import Camera
from raybundle.cli import EXIT_BAD_INPUT, EXIT_OK, main
from raybundle.geometry.rigid import Rigid3
from raybundle.io.colmap import write_model
from raybundle.io.colmap_dense import write_visibility
from raybundle.scene import Reconstruction
from raybundle.synthetic import sample_surface
from raybundle.synthetic.two_view import look_at

o3d = pytest.importorskip("open3d")


def _write_cloud(path, points, normals=None, colors=None):
    """A binary PLY as COLMAP's fusion writes it: float x y z, float nx ny nz, uchar red green blue."""
    fields = [(a, "<f4") for a in "xyz"] + ([(a, "<f4") for a in ("nx", "ny", "nz")] if normals is not None else [])
    fields += [(a, "u1") for a in ("red", "green", "blue")] if colors is not None else []
    rows = np.empty(len(points), dtype=fields)
    for i, a in enumerate("xyz"):
        rows[a] = points[:, i]
    if normals is not None:
        for i, a in enumerate(("nx", "ny", "nz")):
            rows[a] = normals[:, i]
    if colors is not None:
        for i, a in enumerate(("red", "green", "blue")):
            rows[a] = colors[:, i]
    kinds = {"<f4": "float", "u1": "uchar"}
    head = "".join(f"property {kinds[t]} {a}\n" for a, t in fields)
    path.write_bytes(
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{head}end_header\n".encode()
        + rows.tobytes()
    )


def _workspace(folder, sample, normals=True, vis=True):
    folder.mkdir(parents=True)
    colors = np.tile(np.array([[200, 150, 100]], np.uint8), (len(sample.points), 1))
    _write_cloud(folder / "fused.ply", sample.points, sample.normals if normals else None, colors)
    if vis:
        write_visibility(folder / "fused.ply.vis", sample.visibility)
    rec = Reconstruction()
    cid = rec.add_camera(Camera("SIMPLE_PINHOLE", [300.0, 160.0, 120.0], 320, 240))
    for k, c in enumerate(sample.camera_centers):
        R = look_at(c, np.zeros(3))
        rec.add_image(f"im{k:02d}.png", cid, np.zeros((0, 2)), image_id=k + 1, cam_from_world=Rigid3(R, -R @ c))
    write_model(rec, folder / "sparse")
    return folder


@pytest.fixture(scope="module")
def sample():
    return sample_surface("sphere", 2500, noise=0.003, seed=11)


def test_poisson_and_delaunay_write_a_mesh_a_picture_and_a_report(tmp_path, sample, capsys):
    ws = _workspace(tmp_path / "dense", sample)
    for method, name in (("poisson", "mesh.ply"), ("delaunay", "mesh.obj")):
        out = tmp_path / "out" / name
        report = tmp_path / f"{method}.json"
        code = main(
            ["mesh", str(ws), "-o", str(out), "--method", method, "--depth", "6", "--report", str(report), "--quiet"]
        )
        assert code == EXIT_OK, capsys.readouterr().err
        back = o3d.io.read_triangle_mesh(str(out))
        r = np.linalg.norm(np.asarray(back.vertices), axis=1)
        assert len(back.triangles) > 1000 and np.abs(r - 1.0).max() < 0.05
        assert np.allclose(np.asarray(back.vertex_colors)[0] * 255, [200, 150, 100], atol=1)
        assert out.with_suffix(".png").stat().st_size > 5000
        summary = json.loads(report.read_text())
        assert summary["method"] == method and summary["faces"] == len(back.triangles)


def test_poisson_estimates_missing_normals(tmp_path, sample, capsys):
    ws = _workspace(tmp_path / "dense", sample, normals=False, vis=False)
    out = tmp_path / "m.ply"
    assert main(["mesh", str(ws), "-o", str(out), "--depth", "6", "--no-render", "--target-faces", "3000"]) == 0
    assert "estimating them" in capsys.readouterr().out
    back = o3d.io.read_triangle_mesh(str(out))
    assert 0 < len(back.triangles) <= 3000
    assert np.abs(np.linalg.norm(np.asarray(back.vertices), axis=1) - 1.0).max() < 0.06
    assert not out.with_suffix(".png").exists()


def test_bad_input_exits_2_with_a_message(tmp_path, sample, capsys):
    ws = _workspace(tmp_path / "dense", sample, vis=False)
    assert main(["mesh", str(ws), "-o", str(tmp_path / "m.ply"), "--method", "delaunay"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "fused.ply.vis" in err and "--method poisson" in err and "Traceback" not in err
    assert main(["mesh", str(tmp_path / "nowhere"), "-o", str(tmp_path / "m.ply")]) == EXIT_BAD_INPUT
    assert "no such folder" in capsys.readouterr().err
    assert main(["mesh", str(ws), "-o", str(tmp_path / "m.stl")]) == EXIT_BAD_INPUT
    flat = tmp_path / "flat"
    flat.mkdir()
    plane = np.column_stack([np.random.default_rng(0).uniform(size=(100, 2)), np.zeros(100)])
    _write_cloud(flat / "fused.ply", plane, np.tile([0, 0, 1.0], (100, 1)))
    assert main(["mesh", str(flat), "-o", str(tmp_path / "m.ply")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "fused.ply" in err and "one plane" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    _write_cloud(empty / "fused.ply", np.zeros((0, 3)))
    assert main(["mesh", str(empty), "-o", str(tmp_path / "m.ply")]) == EXIT_BAD_INPUT
    assert "empty" in capsys.readouterr().err


def test_the_sfm_mesh_stage(tmp_path, sample, capsys):
    from raybundle.cli.mesh import mesh_stage

    ws = _workspace(tmp_path / "out" / "dense", sample, vis=False)
    code, report = mesh_stage(str(ws), str(tmp_path / "out" / "mesh.ply"), "poisson", lambda _: None)
    assert code == EXIT_OK and report["faces"] > 1000 and (tmp_path / "out" / "mesh.png").is_file()
    assert json.loads((tmp_path / "out" / "mesh.json").read_text())["faces"] == report["faces"]
    code, report = mesh_stage(str(ws), str(tmp_path / "out" / "mesh.ply"), "delaunay", lambda _: None)
    assert code == EXIT_BAD_INPUT and report is None
    # Without the dense stage there is no cloud to mesh: refused before any work.
    assert main(["sfm", str(tmp_path), "-o", str(tmp_path / "sfm"), "--mesh"]) == EXIT_BAD_INPUT
    assert "--mesh needs --dense" in capsys.readouterr().err
