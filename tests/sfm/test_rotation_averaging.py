"""Rotation averaging on seeded synthetic view graphs: noise, outlier edges, gauge, components and bad input."""

import numpy as np
import pytest

from raybundle.geometry.rotation import angle_between, random_rotation, rotvec_to_matrix
from raybundle.sfm.rotation_averaging import RotationAveragingOptions, average_rotations


def view_graph(n=60, neighbours=5, extra=2, noise_deg=1.0, outliers=0.0, seed=0):
    """Random true rotations; a ring of near neighbours plus random long edges; noisy relative rotations, a
    share of them replaced by random ones (their weights drawn from the same range as the good edges')."""
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, n)
    edges = {(i, (i + d) % n) for i in range(n) for d in range(1, neighbours + 1)}
    for i in range(n):
        for j in rng.integers(0, n, extra).tolist():
            if j != i:
                edges.add((i, j))
    edges = np.array(sorted(edges))
    rel = R[edges[:, 1]] @ np.swapaxes(R[edges[:, 0]], 1, 2)
    rel = rotvec_to_matrix(rng.normal(0, np.radians(noise_deg), (len(edges), 3))) @ rel
    bad = rng.random(len(edges)) < outliers
    rel[bad] = random_rotation(rng, int(bad.sum()))
    return R, edges, rel, rng.uniform(50, 500, len(edges)), bad


def aligned_errors_deg(R_true, R_est, root):
    G = R_true[root].T @ R_est[root]  # the world gauge: R_est = R_true·G
    return np.degrees(angle_between(R_true @ G, R_est))


@pytest.mark.parametrize("outliers", [0.0, 0.2])
def test_recovers_rotations_under_noise_and_outlier_edges(outliers):
    R, edges, rel, w, bad = view_graph(outliers=outliers)
    res = average_rotations(len(R), edges, rel, w)
    assert res.estimated.all() and res.rotations.shape == (len(R), 3, 3)
    err = aligned_errors_deg(R, res.rotations, res.root)
    # 1° per axis on each edge (1.7° per edge); averaging over ~14 edges per image beats one edge's noise.
    assert np.median(err) < 0.8 and err.max() < 2.0
    np.testing.assert_allclose(res.rotations[res.root], np.eye(3), atol=1e-12)
    # The outlier edges are found, and nearly every good edge kept.
    assert np.all(~res.inliers[bad])
    assert np.mean(res.inliers[~bad]) > 0.97


def test_exact_relative_rotations_give_exact_rotations():
    R, edges, rel, w, _ = view_graph(n=20, noise_deg=0.0)
    res = average_rotations(len(R), edges, rel, w)
    assert aligned_errors_deg(R, res.rotations, res.root).max() < 1e-6
    assert np.nanmax(res.edge_errors_deg) < 1e-6


def test_only_the_largest_component_is_estimated():
    R, edges, rel, _w, _ = view_graph(n=20, noise_deg=0.0)
    keep = (edges < 17).all(axis=1)  # images 17..19 are left with no edge at all...
    edges2 = np.vstack([edges[keep], [[17, 18]]])  # ...but 17 and 18 form a component of two
    rel2 = np.vstack([rel[keep], (R[18] @ R[17].T)[None]])
    res = average_rotations(20, edges2, rel2)
    assert res.estimated[:17].all() and not res.estimated[17:].any()
    assert np.isnan(res.edge_errors_deg[-1]) and not res.inliers[-1]
    assert "17 images" in res.brief_report()


def test_bad_input_raises():
    _R, edges, rel, w, _ = view_graph(n=10)
    with pytest.raises(ValueError):
        average_rotations(10, edges[:, :1], rel)
    with pytest.raises(ValueError):
        average_rotations(5, edges, rel)  # indices out of range
    with pytest.raises(ValueError):
        average_rotations(10, np.array([[1, 1]]), np.eye(3)[None])
    with pytest.raises(ValueError):
        average_rotations(10, edges, rel, -w)
    with pytest.raises(ValueError):
        RotationAveragingOptions(gm_sigma_deg=0.0).check()
    with pytest.raises(ValueError):
        RotationAveragingOptions(max_iterations=-1).check()
