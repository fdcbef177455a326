"""Tests for raybundle.cluster: feature extraction and pair matching on Dask give what the in-process pool gives, on a
LocalCluster of 2 workers and on a real ``dask scheduler`` + ``dask worker`` started as subprocesses on localhost."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from raybundle.cluster import ClusterOptions, open_engine
from raybundle.features.detect import FeatureOptions
from raybundle.features.extract import extract_features
from raybundle.features.verify import match_images

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]
FEATURES = FeatureOptions(max_num_features=512, max_image_size=320)
PAIRS = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [0, 2]])


def _images(folder: Path) -> list[str]:
    folder.mkdir()
    for k in range(1, 6):
        shutil.copyfile(REPO / "data" / "unityhall" / f"{k}.png", folder / f"{k}.png")
    return [str(folder / f"{k}.png") for k in range(1, 6)]


def _run(paths, workspace, engine):
    features = extract_features(paths, FEATURES, workspace=workspace, engine=engine)
    graph = match_images(features, PAIRS, cameras=[im.camera_prior() for im in features.images], engine=engine)
    return features, graph


def _assert_same(a, b):
    fa, ga = a
    fb, gb = b
    assert [Path(im.path).name for im in fa.images] == [Path(im.path).name for im in fb.images]
    for x, y in zip(fa.images, fb.images, strict=True):
        assert (x.width, x.height) == (y.width, y.height)
        assert np.array_equal(x.keypoints.xy, y.keypoints.xy)
        assert np.array_equal(x.keypoints.descriptors, y.keypoints.descriptors)
    assert set(ga.pairs) == set(gb.pairs) and set(ga.rejected) == set(gb.rejected)
    for p, vp in ga.pairs.items():
        assert np.array_equal(vp.matches, gb.pairs[p].matches)
        assert vp.configuration is gb.pairs[p].configuration


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    work = tmp_path_factory.mktemp("dask")
    paths = _images(work / "images")
    result = _run(paths, str(work / "ws_here"), None)
    assert len(result[1].pairs) >= 3  # the neighbours of this walk around the hall verify
    return work, paths, result


def test_local_cluster_gives_the_in_process_result(reference):
    work, paths, here = reference
    with open_engine(ClusterOptions(workers=2)) as engine:
        assert engine.num_workers == 2 and not engine.shared_workspace
        there = _run(paths, str(work / "ws_dask"), engine)
        # The client wrote the workers' features into its workspace: a second run reads them back.
        again = extract_features(paths, FEATURES, workspace=str(work / "ws_dask"), engine=engine)
    _assert_same(here, there)
    assert again.num_from_cache == len(paths)
    assert len(list((work / "ws_dask" / "features").glob("*.npz"))) == len(paths)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_and_a_worker_in_subprocesses_give_the_same_result(reference, tmp_path):
    _, paths, here = reference
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO / "src"), os.environ.get("PYTHONPATH"))
                                                      if p)}
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    address = f"tcp://127.0.0.1:{port}"
    # The worker runs in its own folder, so it cannot see the test's files by relative path.
    worker_dir = tmp_path / "worker"
    worker_dir.mkdir()
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--nworkers", "1", "--no-dashboard", "--local-directory", str(worker_dir)],
                              env=env, cwd=worker_dir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        engine = open_engine(ClusterOptions(scheduler=address), timeout=60)
        try:
            deadline = time.monotonic() + 60
            while engine.num_workers < 1 and time.monotonic() < deadline:
                time.sleep(0.5)
            assert engine.num_workers == 1
            there = _run(paths, str(tmp_path / "ws"), engine)
        finally:
            engine.close()
    finally:
        for proc in (worker, scheduler):
            proc.terminate()
        for proc in (worker, scheduler):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    _assert_same(here, there)


def test_options():
    assert open_engine(ClusterOptions()) is None
    for bad, match in (({"workers": 0}, "workers"), ({"scheduler": "localhost"}, "tcp://"),
                       ({"scheduler": "tcp://h:1", "workers": 2}, "not both")):
        with pytest.raises(ValueError, match=match):
            ClusterOptions(**bad).check()
