"""``raybundle mvs`` and ``raybundle triangulate`` end to end: outputs, report, resume and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from raybundle.cli import main
from raybundle.io.colmap import read_model, write_model
from raybundle.io.colmap_dense import read_visibility
from raybundle.synthetic.dense_scene import make_dense_scene

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_mvs")
    scene = make_dense_scene(width=96, height=72, num_cameras=4, num_points=600)
    (root / "images").mkdir()
    for iid, rgb in scene.images.items():
        cv2.imwrite(str(root / "images" / scene.reconstruction.images[iid].name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    write_model(scene.reconstruction, root / "sparse")
    return root, scene


def test_mvs_writes_the_workspace_report_and_pictures_then_resumes(small, capsys):
    root, _ = small
    args = ["mvs", str(root / "sparse"), "--images", str(root / "images"), "-o", str(root / "dense"),
            "--iterations", "2", "--num-sources", "3", "--quiet"]
    assert main(args) == 0
    dense = root / "dense"
    report = json.loads((dense / "report.json").read_text())
    assert report["fusion"]["points"] > 500
    assert set(report["seconds"]) >= {"undistortion", "photometric", "geometric", "fusion"}
    for name, st in report["images"].items():
        assert st["valid_fraction_geometric"] > 0.3 and st["depth_range"][0] > 0
        assert (dense / "stereo" / "depth_pictures" / f"{name}.png").is_file()
    assert (dense / "depth_overview.png").is_file() and (dense / "stereo" / "patch-match.cfg").is_file()
    assert len(read_visibility(dense / "fused.ply.vis")) == report["fusion"]["points"]
    json.loads((dense / "report.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    # A second run keeps every finished map.
    assert main([*args, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert all(st["resumed"] for st in again["images"].values())


def test_mvs_bad_input_exits_2_with_a_message(small, tmp_path, capsys):
    root, _ = small
    rec = read_model(root / "sparse")
    for pid in list(rec.points):
        rec.delete_point(pid)
    write_model(rec, tmp_path / "nopoints")
    assert main(["mvs", str(tmp_path / "nopoints"), "--images", str(root / "images"), "-o", str(tmp_path / "d")]) == 2
    assert "no points" in capsys.readouterr().err
    assert main(["mvs", str(tmp_path / "missing"), "--images", str(root / "images"), "-o", str(tmp_path / "d")]) == 2
    assert "missing" in capsys.readouterr().err
    assert main(["mvs", str(root / "sparse"), "--images", str(tmp_path / "nowhere"), "-o", str(tmp_path / "d")]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_triangulate_keeps_the_middlebury_cameras_and_its_points_fall_on_the_temple(tmp_path):
    src = DATA / "middlebury_templeSparseRing"
    lines = (src / "templeSR_par.txt").read_text().splitlines()
    keep = lines[1:6]
    (tmp_path / "images").mkdir()
    for line in keep:
        name = line.split()[0]
        (tmp_path / "images" / name).write_bytes((src / name).read_bytes())
    (tmp_path / "par.txt").write_text("\n".join([str(len(keep)), *keep]) + "\n")
    out = tmp_path / "model"
    assert main(["triangulate", str(tmp_path / "par.txt"), "--images", str(tmp_path / "images"), "-o", str(out),
                 "--threads", "1", "--quiet"]) == 0
    rec = read_model(out)
    assert rec.num_points > 200 and rec.mean_reprojection_error < 1.5
    pts = np.stack([p.xyz for p in rec.points.values()])
    inside = np.ones(len(pts), bool)
    for line in keep:
        f = line.split()
        K, R, t = (np.array(f[1:10], float).reshape(3, 3), np.array(f[10:19], float).reshape(3, 3),
                   np.array(f[19:22], float))
        # The poses are the file's, untouched.
        img = rec.images[rec.image_id_by_name(f[0])]
        np.testing.assert_allclose(img.cam_from_world.rotation, R, atol=1e-9)
        uv = (K @ (R @ pts.T + t[:, None])).T
        u, v = np.rint(uv[:, :2] / uv[:, 2:]).astype(int).T
        gray = cv2.imread(str(src / f[0]), cv2.IMREAD_GRAYSCALE)
        ok = (u >= 0) & (u < gray.shape[1]) & (v >= 0) & (v < gray.shape[0])
        silhouette = cv2.dilate((gray > 30).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        inside &= ~ok | silhouette[np.clip(v, 0, gray.shape[0] - 1), np.clip(u, 0, gray.shape[1] - 1)]
    assert np.mean(inside) > 0.95  # measured 0.968 (a few mismatches on the repeated columns survive)
