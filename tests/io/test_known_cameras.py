"""Known-camera models from Middlebury and Strecha camera files, checked against the files' projection matrices."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raybundle.io.known_cameras import model_from_middlebury, model_from_strecha
from raybundle.io.strecha import read_strecha_cameras

DATA = Path(__file__).resolve().parents[1] / "data"


def test_middlebury_model_projects_like_the_par_file():
    par = DATA / "middlebury_templeSparseRing" / "templeSR_par.txt"
    rec = model_from_middlebury(par, 640, 480)
    assert rec.num_registered_images == 16 and not rec.points
    first = par.read_text().splitlines()[1].split()
    K, R, t = (np.array(first[1:10], float).reshape(3, 3), np.array(first[10:19], float).reshape(3, 3),
               np.array(first[19:22], float))
    img = rec.images[rec.image_id_by_name(first[0])]
    X = np.array([[0.0, 0.05, 0.0], [-0.02, 0.1, 0.01]])
    expected = (K @ (R @ X.T + t[:, None])).T
    cam = rec.cameras[img.camera_id]
    pc = img.cam_from_world.apply(X)
    uv = pc[:, :2] / pc[:, 2:] * cam.params[:2] + cam.params[2:]
    np.testing.assert_allclose(uv, expected[:, :2] / expected[:, 2:], atol=1e-9)
    assert (cam.model, cam.width, cam.height) == ("PINHOLE", 640, 480)


def test_strecha_model_keeps_cameras_and_names():
    folder = DATA / "strecha_Herz-Jesus-P8"
    cams = read_strecha_cameras(folder)
    rec = model_from_strecha(folder)
    assert sorted(rec.images[i].name for i in rec.registered_image_ids()) == sorted(cams)
    for iid in rec.registered_image_ids():
        img = rec.images[iid]
        np.testing.assert_allclose(img.cam_from_world.matrix(), cams[img.name].cam_from_world.matrix())
