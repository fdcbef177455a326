"""Seeded synthetic data with ground truth: BAL-like bundle-adjustment problems (bundle) and two-view scenes
(two_view), for the tests and benchmarks."""

from raybundle.synthetic.bundle import LAYOUTS, SyntheticOptions, SyntheticScene, make_problem
from raybundle.synthetic.two_view import DEFAULT_K, TwoViewScene, look_at, make_two_view_scene

__all__ = [
    "DEFAULT_K",
    "LAYOUTS",
    "SyntheticOptions",
    "SyntheticScene",
    "TwoViewScene",
    "look_at",
    "make_problem",
    "make_two_view_scene",
]
