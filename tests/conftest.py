"""Shared fixtures: the small real data shipped in tests/data, and the optional full datasets of extended tests.

Every default test reads its real data from ``tests/data`` (fixture ``test_data``; each folder has a SOURCE.md),
or from the sample in ``data/`` (fixture ``repo_data``), so a fresh clone runs the whole default suite without
skips. Tests that need data too large to ship are marked ``@pytest.mark.extended``; pyproject.toml deselects
them by default. Run them with ``RAYBUNDLE_DATASETS=/path/to/datasets pytest -m extended``: the fixture
``datasets`` is that folder, and it is never looked for anywhere else.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]
TEST_DATA = Path(__file__).resolve().parent / "data"
DATASETS_ENV = "RAYBUNDLE_DATASETS"

# Property tests: reproducible (a fixed seed per test, no example database written into the checkout) and without
# per-example deadlines (the first example of a test may include numba compilation).
settings.register_profile("raybundle", derandomize=True, database=None, deadline=None)
settings.load_profile("raybundle")


def pytest_collection_modifyitems(config, items):
    """Only extended tests may use the optional ``datasets`` fixture: a default test must run on a fresh clone."""
    bad = [item.nodeid for item in items if "datasets" in getattr(item, "fixturenames", ())
           and item.get_closest_marker("extended") is None]
    if bad:
        raise pytest.UsageError(f"tests using the 'datasets' fixture must be marked @pytest.mark.extended: {bad}")


@pytest.fixture(scope="session")
def test_data() -> Path:
    """tests/data: small real files shipped with the repository (see each folder's SOURCE.md)."""
    return TEST_DATA


@pytest.fixture(scope="session")
def repo_data() -> Path:
    """data/: the sample data of the README (Unity Hall images and calibration, ladybug-49 as .bz2)."""
    return REPO / "data"


@pytest.fixture(scope="session")
def datasets() -> Path:
    """The full datasets folder named by $RAYBUNDLE_DATASETS, for extended tests only."""
    value = os.environ.get(DATASETS_ENV, "")
    if not value:
        pytest.skip(f"extended test: set {DATASETS_ENV} to the datasets folder")
    path = Path(value)
    if not path.is_dir():
        pytest.fail(f"{DATASETS_ENV}={value} is not a folder")
    return path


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
