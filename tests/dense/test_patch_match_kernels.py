"""The plane-induced NCC cost of the PatchMatch kernel against a plain numpy evaluation of the same definition:
the homography of the hypothesis's plane, bilinear samples of the source (scipy's map_coordinates, clamped at
the border), and the bilaterally weighted NCC of the window."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from raybundle.dense._patch_match_kernels import MAX_COST, _source_costs, _window
from raybundle.dense.patch_match import _window_offsets


def _setup(seed=0, h=60, w=80, num_src=3):
    rng = np.random.default_rng(seed)
    K = np.array([[70.0, 0, w / 2], [0, 72.0, h / 2], [0, 0, 1]])
    ref = rng.random((h, w)).astype(np.float32)
    srcs = rng.random((num_src, h, w)).astype(np.float32)
    rs = Rotation.from_rotvec(rng.normal(size=(num_src, 3)) * 0.05).as_matrix()
    ts = rng.normal(size=(num_src, 3)) * 0.2
    return K, ref, srcs, rs, ts


def _numpy_cost(K, ref_img, src_img, R, t, x, y, d, n, offs, sigma_color, sigma_spatial):
    kinv = np.linalg.inv(K)
    X = d * (kinv @ [x, y, 1.0]) / (kinv @ [x, y, 1.0])[2]
    H = K @ (R + np.outer(t, n) / (n @ X)) @ kinv
    q = np.column_stack([x + offs[:, 0], y + offs[:, 1], np.ones(len(offs))])
    p = q @ H.T
    u, v = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    h, w = ref_img.shape
    u = np.clip(u, 0, w - 1.001)
    v = np.clip(v, 0, h - 1.001)
    vals = map_coordinates(src_img.astype(np.float64), [v, u], order=1)
    qx = np.clip(x + offs[:, 0], 0, w - 1)
    qy = np.clip(y + offs[:, 1], 0, h - 1)
    rv = ref_img[qy, qx].astype(np.float64)
    wt = np.exp(-((rv - ref_img[y, x]) ** 2) / (2 * sigma_color ** 2)
                - (offs ** 2).sum(1) / (2 * sigma_spatial ** 2))
    wt /= wt.sum()
    mr, ms = wt @ rv, wt @ vals
    cov = wt @ (rv * vals) - mr * ms
    return 1.0 - cov / np.sqrt((wt @ rv ** 2 - mr ** 2) * (wt @ vals ** 2 - ms ** 2))


@pytest.mark.parametrize("x, y", [(40, 30), (6, 5), (2, 57), (77, 1)])  # inside, and windows over the border
@pytest.mark.parametrize("radius, step", [(5, 2), (3, 1), (4, 4)])
def test_source_costs_match_a_numpy_evaluation(x, y, radius, step):
    K, ref, srcs, rs, ts = _setup()
    offs = _window_offsets(radius, step)
    m, num_src = len(offs), len(srcs)
    wts, rvals = np.empty(m), np.empty(m)
    mr, vr = _window(ref, x, y, offs, 0.2, float(radius), wts, rvals)
    n = np.array([0.1, -0.2, -1.0])
    n /= np.linalg.norm(n)
    photo, fb = np.empty(num_src), np.empty(num_src)
    kinv = np.linalg.inv(K)
    hw = np.array([ref.shape] * num_src, dtype=np.int64)
    ks = np.stack([K] * num_src)
    _source_costs(x, y, 3.0, n[0], n[1], n[2], offs, wts, rvals, mr, vr, kinv, srcs, hw, ks, rs, ts,
                  np.stack([kinv] * num_src), False, np.zeros((num_src, 1, 1), np.float32), K, photo, fb)
    for s in range(num_src):
        expected = _numpy_cost(K, ref, srcs[s], rs[s], ts[s], x, y, 3.0, n, offs, 0.2, float(radius))
        # A source that does not see the window's centre costs the maximum, whatever the window.
        kinv_p = np.linalg.inv(K) @ [x, y, 1.0]
        X = 3.0 * kinv_p / kinv_p[2]
        c = K @ (rs[s] @ X + ts[s])
        centre_inside = 0 <= c[0] / c[2] <= ref.shape[1] - 1 and 0 <= c[1] / c[2] <= ref.shape[0] - 1
        if centre_inside:
            assert photo[s] == pytest.approx(min(max(expected, 0.0), MAX_COST), abs=1e-6)  # float32 pixel differences
        else:
            assert photo[s] == MAX_COST
