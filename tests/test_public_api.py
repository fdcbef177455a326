"""The public API: every package's ``__all__`` resolves, and the top-level names load lazily."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

import raybundle

PACKAGES = ["scene", "camera", "geometry", "robust", "optim", "io", "features", "sfm", "registration",
            "calibration", "synthetic", "dense", "report", "viewer", "mesh", "nerf"]
SRC = str(Path(raybundle.__file__).resolve().parents[1])


def _run(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter that imports this checkout's raybundle."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                          check=False)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_name_in_a_packages_all_resolves(package):
    module = importlib.import_module(f"raybundle.{package}")
    names = module.__all__
    assert names and len(set(names)) == len(names), f"raybundle.{package}.__all__ is empty or has duplicates"
    missing = [name for name in names if not hasattr(module, name)]
    assert not missing, f"raybundle.{package}.__all__ names {missing}, which it does not define"


def test_top_level_names_resolve_to_their_defining_objects():
    assert len(set(raybundle.__all__)) == len(raybundle.__all__)
    for name in raybundle.__all__:
        value = getattr(raybundle, name)
        home = importlib.import_module(value.__module__)
        assert getattr(home, name) is value, name
        assert name in dir(raybundle)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        raybundle.not_a_name  # noqa: B018


def test_the_names_the_readme_uses():
    from raybundle import registration

    for name in ("read_bal", "write_bal", "bundle_adjust", "SolverOptions", "BundleConfig", "BundleProblem",
                 "Gauge", "Camera", "Reconstruction", "estimate_fundamental", "estimate_essential",
                 "estimate_homography", "estimate_absolute_pose", "triangulate_points", "reconstruct_images",
                 "SfmOptions", "read_model", "write_model", "calibrate_camera", "umeyama", "icp",
                 "estimate_similarity"):
        assert name in raybundle.__all__, name
    assert callable(registration.estimate_similarity) and callable(registration.align_and_compare_poses)


def test_import_raybundle_is_cheap():
    proc = _run("import sys, raybundle\n"
                "heavy = [m for m in ('numba', 'cv2', 'matplotlib', 'scipy') if m in sys.modules]\n"
                "assert not heavy, heavy\n"
                "raybundle.Camera\n"
                "assert 'cv2' not in sys.modules and 'matplotlib' not in sys.modules\n")
    assert proc.returncode == 0, proc.stderr
