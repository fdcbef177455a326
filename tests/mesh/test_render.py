"""raybundle.mesh.render: three shaded views in one PNG."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from raybundle.mesh.postprocess import from_open3d
from raybundle.mesh.render import render_views, shade

o3d = pytest.importorskip("open3d")


def test_shade_is_a_lit_disc_on_white():
    sphere = from_open3d(o3d.geometry.TriangleMesh.create_sphere(1.0, 30))
    image = shade(sphere, [0, -5, 0], [0, 0, 0], [0, 0, 1], size=101)
    gray = image.mean(axis=2)
    assert gray[0, 0] == 1.0 and gray[50, 50] < 1.0
    assert gray[50, 50] > gray[50, 30]  # brightest facing the light at the eye


def test_render_views_writes_three_panels(tmp_path):
    box = from_open3d(o3d.geometry.TriangleMesh.create_box(1.0, 0.5, 0.3))
    path = tmp_path / "mesh.png"
    render_views(box, path, size=120)
    image = np.asarray(Image.open(path).convert("L"), dtype=float)
    thirds = np.array_split(image, 3, axis=1)
    assert all((t < 200).mean() > 0.02 for t in thirds)
