"""Seeded synthetic data with ground truth: BAL-like bundle-adjustment problems (bundle), two-view scenes
(two_view) and samples of known surfaces (surfaces), for the tests and benchmarks."""

from raybundle.synthetic.bundle import LAYOUTS, SyntheticOptions, SyntheticScene, make_problem
from raybundle.synthetic.surfaces import SurfaceSample, sample_surface
from raybundle.synthetic.two_view import DEFAULT_K, TwoViewScene, look_at, make_two_view_scene

__all__ = [
    "DEFAULT_K",
    "LAYOUTS",
    "SurfaceSample",
    "SyntheticOptions",
    "SyntheticScene",
    "TwoViewScene",
    "look_at",
    "make_problem",
    "make_two_view_scene",
    "sample_surface",
]
