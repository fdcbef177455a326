"""Shared fixtures: where the real datasets live (../shared/datasets beside the checkout, read-only)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("RAYBUNDLE_DATASETS", REPO.parent / "shared" / "datasets"))


@pytest.fixture(scope="session")
def datasets() -> Path:
    if not DATASETS.is_dir():
        pytest.skip(f"real datasets not found at {DATASETS}")
    return DATASETS


def _dense_jacobian(ev, lin) -> np.ndarray:
    """The full (2M, n + 3P) bundle Jacobian assembled from the kernel's per-observation blocks."""
    st = ev.structure
    m, num_points = ev.obs_img.size, ev.problem.num_points
    jac = np.zeros((2 * m, st.n + 3 * num_points))
    for e in range(m):
        for side in range(2):
            b = st.obs_blocks[e, side]
            if b >= 0:
                c0 = 0 if side == 0 else 6
                jac[2 * e:2 * e + 2, st.boff[b]:st.boff[b] + st.bsize[b]] = lin.jc[e, :, c0:c0 + st.bsize[b]]
        p = ev.obs_pt[e]
        jac[2 * e:2 * e + 2, st.n + 3 * p:st.n + 3 * p + 3] = lin.jp[e]
    return jac


@pytest.fixture
def dense_jacobian():
    return _dense_jacobian
