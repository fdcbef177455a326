"""Run folders for the report tests: the committed templeSparseRing run, copied so that a test may add to it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
TEMPLE_RUN = DATA / "report_templeSparseRing"


@pytest.fixture
def temple_run(tmp_path) -> Path:
    """A copy of the templeSparseRing run whose report.json names the images by their absolute path."""
    import json

    run = tmp_path / "temple"
    shutil.copytree(TEMPLE_RUN, run)
    report = json.loads((run / "report.json").read_text())
    report["images_dir"] = str(DATA / "middlebury_templeSparseRing")
    (run / "report.json").write_text(json.dumps(report))
    return run
