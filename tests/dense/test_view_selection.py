"""Source views and depth ranges from the sparse model of the synthetic scene, against its true geometry."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.dense.view_selection import ViewSelectionOptions, depth_ranges, select_source_views
from raybundle.synthetic.dense_scene import make_dense_scene


@pytest.fixture(scope="module")
def scene():
    return make_dense_scene(width=96, height=72, num_cameras=7, num_points=800)


def test_sources_are_the_nearest_views_on_the_arc_but_not_the_reference(scene):
    rec = scene.reconstruction
    sources = select_source_views(rec, ViewSelectionOptions(num_sources=2))
    ids = rec.registered_image_ids()
    for k, rid in enumerate(ids):
        assert rid not in sources[rid] and len(sources[rid]) == 2
        # Cameras are evenly spaced on the arc (13° apart): the two best are within two steps of the reference.
        assert all(abs(ids.index(s) - k) <= 2 for s in sources[rid])
        assert min(abs(ids.index(s) - k) for s in sources[rid]) == 1
    # The centre view's neighbours on both sides share the most points at a good angle.
    centre = ids[3]
    assert set(sources[centre]) <= {ids[1], ids[2], ids[4], ids[5]}


def test_min_angle_excludes_every_source(scene):
    sources = select_source_views(scene.reconstruction, ViewSelectionOptions(min_triangulation_angle_deg=85))
    assert all(not s for s in sources.values())


def test_depth_ranges_contain_the_true_depths(scene):
    ranges = depth_ranges(scene.reconstruction)
    for iid, (lo, hi) in ranges.items():
        depth = scene.depths[iid]
        seen = depth[depth > 0]
        # The sparse points cover the visible surface, so the widened percentiles bracket nearly all true depths.
        assert np.mean((seen >= lo) & (seen <= hi)) > 0.97
        assert lo > 0 and hi < 3 * seen.max()
