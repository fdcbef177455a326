"""The live viewer: ``raybundle view`` serves the page, prints its URL and stops on Ctrl-C in bounded time; the
scene holds a textured frustum per registered image and every point (checked through viser's own handles)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import raybundle

pytest.importorskip("viser", reason="the viewer needs viser (the viewer extra)")

DATA = Path(__file__).resolve().parents[1] / "data"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def temple_run(tmp_path) -> Path:
    run = tmp_path / "temple"
    shutil.copytree(DATA / "report_templeSparseRing", run)
    report = json.loads((run / "report.json").read_text())
    report["images_dir"] = str(DATA / "middlebury_templeSparseRing")
    (run / "report.json").write_text(json.dumps(report))
    return run


def test_scene_holds_a_textured_frustum_per_camera_and_every_point(temple_run):
    import viser

    from raybundle.io.colmap import read_model
    from raybundle.viewer import start_viewer

    rec = read_model(temple_run / "sparse" / "0")
    viewer = start_viewer(temple_run, port=_free_port())
    try:
        handles = viewer.server.scene._handle_from_node_name  # viser's registry of scene nodes
        frusta = [h for h in handles.values() if isinstance(h, viser.CameraFrustumHandle)]
        clouds = [h for h in handles.values() if isinstance(h, viser.PointCloudHandle)]
        assert len(frusta) == len(viewer.frusta) == rec.num_registered_images == 16
        assert all(h.image is not None and h.image.ndim == 3 for h in frusta)  # textured with the photographs
        assert len(clouds) == 1 and clouds[0].points.shape == (rec.num_points, 3)
        # Each frustum sits at its camera centre.
        first = rec.images[rec.registered_image_ids()[0]]
        np.testing.assert_allclose(viewer.frusta[first.name].position, first.projection_center(), atol=1e-6)
        with urllib.request.urlopen(viewer.url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
    finally:
        viewer.stop()


def test_the_command_prints_its_url_and_stops_on_ctrl_c(temple_run):
    port = _free_port()
    src = str(Path(raybundle.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]),
           "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "raybundle.cli", "view", str(temple_run), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        # viser prints its own banner first; raybundle's line follows once the scene is built.
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not any(s.startswith("viewer:") for s in lines):
            line = proc.stdout.readline()
            if not line:  # the process ended
                break
            lines.append(line)
        ours = next((s for s in lines if s.startswith("viewer:")), "")
        assert f"http://localhost:{port}" in ours and "16 cameras" in ours, lines
        with urllib.request.urlopen(f"http://localhost:{port}", timeout=30) as page:
            assert page.status == 200
        start = time.monotonic()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert time.monotonic() - start < 30
        rest = proc.communicate(timeout=10)
        assert "viewer stopped" in rest[0] and "Traceback" not in rest[1]
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_folder_without_a_run_exits_2(tmp_path):
    from raybundle.cli import main

    assert main(["view", str(tmp_path), "--port", str(_free_port())]) == 2
    assert main(["report", str(tmp_path)]) == 2
    assert main(["report", str(tmp_path / "absent")]) == 2
