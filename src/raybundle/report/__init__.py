"""Reports of a run: one self-contained HTML page of everything a run folder holds (``write_report``), and the
static PNG figures of the command line (``figures``).

The report reads what the stages wrote (``load_run``) and marks missing what they did not; plotly.js (the 2-D
figures) and the 3-D view's own WebGL renderer (``scene3d``) are embedded in the page, so it opens offline.
Importing this package costs no plotly import.
"""

from raybundle.report.figures import plot_point_views, plot_reconstruction
from raybundle.report.html import SECTIONS, ReportOptions, ReportSummary, build_report, write_report
from raybundle.report.run import RunOutputs, load_run

__all__ = [
    "SECTIONS",
    "ReportOptions",
    "ReportSummary",
    "RunOutputs",
    "build_report",
    "load_run",
    "plot_point_views",
    "plot_reconstruction",
    "write_report",
]
