"""The static figures: PNGs written atomically, without matplotlib warnings or global state."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import raybundle
from raybundle.report.figures import plot_reconstruction
from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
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


def test_leaves_matplotlibs_global_state_alone(tmp_path):
    """No backend switch and no pyplot: a caller's interactive matplotlib session is untouched."""
    code = ("import sys, matplotlib\n"
            "backend = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
            "from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem\n"
            "from raybundle.report.figures import plot_reconstruction\n"
            "from raybundle.synthetic.bundle import make_problem\n"
            "scene = make_problem(num_cameras=3, num_points=30, seed=4)\n"
            "rec = reconstruction_from_bundle_problem(scene.ground_truth)\n"
            f"plot_reconstruction(rec, {str(tmp_path / 'm.png')!r})\n"
            "assert dict.__getitem__(matplotlib.rcParams, 'backend') == backend\n"
            "assert 'matplotlib.pyplot' not in sys.modules\n")
    src = str(Path(raybundle.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "m.png").stat().st_size > 1000
