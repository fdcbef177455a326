"""Seeded synthetic data with ground truth: BAL-like bundle-adjustment problems (bundle) and two-view scenes
(two_view) and match graphs for the mappers (match_graph), for the tests and benchmarks."""

from raybundle.synthetic.bundle import LAYOUTS, SyntheticOptions, SyntheticScene, make_problem
from raybundle.synthetic.match_graph import SyntheticMatchGraph, make_match_graph
from raybundle.synthetic.two_view import DEFAULT_K, TwoViewScene, look_at, make_two_view_scene

__all__ = [
    "DEFAULT_K",
    "LAYOUTS",
    "SyntheticMatchGraph",
    "SyntheticOptions",
    "SyntheticScene",
    "TwoViewScene",
    "look_at",
    "make_match_graph",
    "make_problem",
    "make_two_view_scene",
]
