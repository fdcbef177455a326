"""raybundle.synthetic.surfaces: samples lie on their surface with its normals, visibility is unoccluded."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.synthetic import sample_surface
from raybundle.synthetic.surfaces import SURFACES, surface_normals


@pytest.mark.parametrize("name", sorted(SURFACES))
def test_samples_lie_on_the_surface_with_its_normals(name):
    s = sample_surface(name, 1500, seed=3)
    x, n = s.points[~s.is_outlier], s.normals[~s.is_outlier]
    assert len(x) > 1000
    np.testing.assert_allclose(s.surface.sdf(x), 0.0, atol=1e-9)
    assert np.einsum("ij,ij->i", n, surface_normals(s.surface, x)).min() > 0.999
    # Every sample is seen, and only from cameras in front of it.
    assert s.visibility.counts().min() >= 1
    rays = s.camera_centers[s.visibility.image_indices] - x[s.visibility.point_of_entry()]
    assert np.all(np.einsum("ij,ij->i", n[s.visibility.point_of_entry()], rays) > 0)


def test_torus_hides_part_of_itself_and_outliers_keep_away():
    s = sample_surface("torus", 1500, outlier_fraction=0.05, seed=1)
    inl = ~s.is_outlier
    assert s.is_outlier.sum() == round(0.05 * inl.sum())
    assert s.surface.sdf(s.points[s.is_outlier]).min() > 0.1
    # Check the visibility independently: 400 points along each sight line stay outside the torus.
    entry = s.visibility.point_of_entry()
    x, c = s.points[entry], s.camera_centers[s.visibility.image_indices]
    t = np.linspace(0.01, 1.0, 400)
    along = x[:, None] + t[None, :, None] * (c - x)[:, None]
    assert s.surface.sdf(along.reshape(-1, 3)).min() > -1e-3
    # Some camera in front of a sample is hidden behind the other side of the ring.
    pts, normals = s.points[inl], s.normals[inl]
    facing = np.einsum("ik,ijk->ij", normals, s.camera_centers[None] - pts[:, None]) > 0.1 * np.linalg.norm(
        s.camera_centers[None] - pts[:, None], axis=2
    )
    assert facing.sum() > s.visibility.counts()[inl].sum() * 1.05
    with pytest.raises(ValueError, match="unknown surface"):
        sample_surface("cone", 10)
