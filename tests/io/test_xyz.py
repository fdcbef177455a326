"""Tests for raybundle.io.xyz: text columns and .npy point arrays, against numpy's own readers."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import InputError, MissingInputError
from raybundle.io.xyz import read_npy_points, read_xyz


def test_read_xyz_matches_loadtxt(tmp_path):
    pts = np.random.default_rng(0).normal(size=(20, 6))
    np.savetxt(tmp_path / "p.xyz", pts, header="x y z nx ny nz")
    got = read_xyz(tmp_path / "p.xyz")
    assert got.shape == (20, 3) and np.array_equal(got, np.loadtxt(tmp_path / "p.xyz")[:, :3])
    (tmp_path / "c.txt").write_text("1,2,3\n\n# note\n4 5 6 # trailing\n")
    assert np.array_equal(read_xyz(tmp_path / "c.txt"), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "e.txt").write_text("")
    assert read_xyz(tmp_path / "e.txt").shape == (0, 3)


@pytest.mark.parametrize("content", ["1 2 3\n1 2\n", "1 2 3\n1 2 z\n", "1 2 3\n1 nan 3\n"])
def test_read_xyz_bad_rows(tmp_path, content):
    (tmp_path / "b.xyz").write_text(content)
    with pytest.raises(InputError) as info:
        read_xyz(tmp_path / "b.xyz")
    assert info.value.line == 2
    with pytest.raises(MissingInputError):
        read_xyz(tmp_path / "none.xyz")


def test_read_npy(tmp_path):
    pts = np.random.default_rng(1).normal(size=(7, 3)).astype(np.float32)
    np.save(tmp_path / "p.npy", pts)
    got = read_npy_points(tmp_path / "p.npy")
    assert got.dtype == np.float64 and np.array_equal(got, pts)
    np.save(tmp_path / "bad.npy", np.zeros((4, 2)))
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        read_npy_points(tmp_path / "bad.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(InputError, match=r"junk\.npy"):
        read_npy_points(tmp_path / "junk.npy")
    np.save(tmp_path / "nan.npy", np.full((2, 3), np.nan))
    with pytest.raises(InputError, match="not finite"):
        read_npy_points(tmp_path / "nan.npy")
    with pytest.raises(MissingInputError):
        read_npy_points(tmp_path / "none.npy")
