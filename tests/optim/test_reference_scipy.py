"""raybundle against scipy.optimize.least_squares on the real ladybug-49 subsample, same objective.

SciPy runs the Cookbook setup (trf, x_scale="jac", lsmr, ftol=1e-4) on the raw BAL formula (cameras look down
−z, y up) with a finite-difference Jacobian on the sparsity pattern; nothing of raybundle's is used on that side
but the file's numbers.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

import raybundle

SHRINK = "bal/ladybug-problem-49-7776-pre-shrink-1800.txt"


def read_raw_bal(path):
    tokens = open(path).read().split()
    nc, np_, no = (int(t) for t in tokens[:3])
    obs = np.array(tokens[3:3 + 4 * no], dtype=float).reshape(no, 4)
    rest = np.array(tokens[3 + 4 * no:], dtype=float)
    return (rest[:9 * nc].reshape(nc, 9), rest[9 * nc:].reshape(np_, 3), obs[:, 0].astype(int),
            obs[:, 1].astype(int), obs[:, 2:])


def rotate(points, rot_vecs):
    theta = np.linalg.norm(rot_vecs, axis=1)[:, None]
    with np.errstate(invalid="ignore"):
        v = np.nan_to_num(rot_vecs / theta)
    dot = np.sum(points * v, axis=1)[:, None]
    return np.cos(theta) * points + np.sin(theta) * np.cross(v, points) + dot * (1 - np.cos(theta)) * v


def bal_residuals(params, nc, np_, ci, pi, xy):
    cams = params[:nc * 9].reshape(nc, 9)
    pts = params[nc * 9:].reshape(np_, 3)
    p = rotate(pts[pi], cams[ci, :3]) + cams[ci, 3:6]
    p = -p[:, :2] / p[:, 2, None]
    r2 = np.sum(p**2, axis=1)
    f, k1, k2 = cams[ci, 6], cams[ci, 7], cams[ci, 8]
    return (p * (f * (1 + k1 * r2 + k2 * r2**2))[:, None] - xy).ravel()


def sparsity(nc, np_, ci, pi):
    m = ci.size * 2
    a = lil_matrix((m, nc * 9 + np_ * 3), dtype=int)
    rows = np.arange(ci.size)
    for s in range(9):
        a[2 * rows, ci * 9 + s] = 1
        a[2 * rows + 1, ci * 9 + s] = 1
    for s in range(3):
        a[2 * rows, nc * 9 + pi * 3 + s] = 1
        a[2 * rows + 1, nc * 9 + pi * 3 + s] = 1
    return a


@pytest.fixture(scope="module")
def scipy_reference(test_data):
    cams, pts, ci, pi, xy = read_raw_bal(test_data / SHRINK)
    x0 = np.concatenate([cams.ravel(), pts.ravel()])
    res = least_squares(bal_residuals, x0, jac_sparsity=sparsity(len(cams), len(pts), ci, pi), x_scale="jac",
                        ftol=1e-4, method="trf", tr_solver="lsmr", args=(len(cams), len(pts), ci, pi, xy))
    initial = 0.5 * np.sum(bal_residuals(x0, len(cams), len(pts), ci, pi, xy) ** 2)
    return initial, res.cost


def test_final_cost_within_a_thousandth_of_scipy(test_data, scipy_reference):
    initial, scipy_cost = scipy_reference
    problem = raybundle.read_bal(test_data / SHRINK)
    summary = raybundle.bundle_adjust(problem)
    assert summary.initial_cost == pytest.approx(initial, rel=1e-9)  # the same objective at the same start
    assert summary.termination is raybundle.Termination.CONVERGENCE
    assert abs(summary.final_cost - scipy_cost) / scipy_cost < 1e-3
    assert summary.final_cost < 0.02 * initial
