"""Seeded synthetic data with ground truth: BAL-like bundle-adjustment problems (bundle), two-view scenes
(two_view), match graphs for the mappers (match_graph) and samples of known surfaces (surfaces), for the
tests and benchmarks."""

from raybundle.synthetic.bundle import LAYOUTS, SyntheticOptions, SyntheticScene, make_problem
from raybundle.synthetic.match_graph import SyntheticMatchGraph, keypoints_and_matches, make_match_graph
from raybundle.synthetic.surfaces import SurfaceSample, sample_surface
from raybundle.synthetic.two_view import DEFAULT_K, TwoViewScene, look_at, make_two_view_scene

__all__ = [
    "DEFAULT_K",
    "LAYOUTS",
    "SurfaceSample",
    "SyntheticMatchGraph",
    "SyntheticOptions",
    "SyntheticScene",
    "TwoViewScene",
    "keypoints_and_matches",
    "look_at",
    "make_match_graph",
    "make_problem",
    "make_two_view_scene",
    "sample_surface",
]
