"""The reconstruction picture: a PNG written atomically, without matplotlib warnings."""

import warnings

import pytest

from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
from raybundle.sfm.plot import plot_reconstruction
from raybundle.synthetic.bundle import make_problem


def test_writes_a_png_of_cameras_and_points(tmp_path):
    rec = reconstruction_from_bundle_problem(make_problem(num_cameras=5, num_points=200, seed=1).ground_truth)
    path = tmp_path / "model.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_reconstruction(rec, path, "five cameras")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["model.png"]  # no temporary file left behind


def test_unwritable_folder_raises(tmp_path):
    rec = reconstruction_from_bundle_problem(make_problem(num_cameras=3, num_points=50, seed=2).ground_truth)
    with pytest.raises(OSError):
        plot_reconstruction(rec, tmp_path / "missing" / "model.png")
