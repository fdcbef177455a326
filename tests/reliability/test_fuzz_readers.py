"""Property-based fuzzing of the readers of user files: BAL, COLMAP (text and binary), PLY, matchingI.txt and
transforms.json. Random bytes, and valid files with bytes flipped, cut, repeated or inserted, must give a result
or the documented ``InputError`` (naming the file), never another exception, and must be read quickly.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from _hostile import DATA, DUBROVNIK
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from raybundle.errors import InputError
from raybundle.io.bal import read_bal
from raybundle.io.colmap import read_model, write_model
from raybundle.io.matching_txt import read_matching_txt
from raybundle.io.nerf import read_transforms_json
from raybundle.io.ply import read_ply, write_ply

# Each example must finish in this many seconds (files are at most a few KB: anything slower is a quadratic or
# a hang). Generous, as the machine running the suite is shared.
MAX_SECONDS = 2.0
FUZZ = settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow], deadline=None)


def _colmap_seed(folder: Path, binary: bool) -> dict[str, bytes]:
    from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
    from raybundle.synthetic.bundle import make_problem

    problem = make_problem(num_cameras=3, num_points=8, camera_model="SIMPLE_RADIAL", seed=2).ground_truth
    rec = reconstruction_from_bundle_problem(problem, colors=np.full((problem.num_points, 3), 128))
    write_model(rec, folder, binary=binary)
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _two_frames(path: Path) -> bytes:
    doc = json.loads(path.read_text())
    doc["frames"] = doc["frames"][:2]
    return json.dumps(doc, indent=2).encode()


def _seeds() -> dict[str, bytes | dict[str, bytes]]:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_ply(tmp / "a.ply", np.arange(30.0).reshape(10, 3), np.full((10, 3), 7, np.uint8))
        write_ply(tmp / "b.ply", np.arange(12.0).reshape(4, 3), binary=False)
        (tmp / "text").mkdir()
        (tmp / "bin").mkdir()
        return {
            "bal": DUBROVNIK.read_bytes(),
            "ply_binary": (tmp / "a.ply").read_bytes(),
            "ply_ascii": (tmp / "b.ply").read_bytes(),
            "matching": b"\n".join(
                (DATA / "wpi_rbe549_p3data_unityhall" / "matching1.txt").read_bytes().splitlines()[:12]
            )
            + b"\n",
            "transforms": _two_frames(DATA / "nerf_synthetic_lego_train" / "transforms_train.json"),
            "colmap_text": _colmap_seed(tmp / "text", binary=False),
            "colmap_binary": _colmap_seed(tmp / "bin", binary=True),
        }


SEEDS = _seeds()


@st.composite
def mutated(draw, seed: bytes) -> bytes:
    """``seed`` with a few random edits: a byte replaced, a cut, a span repeated or random bytes inserted."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "repeat", "insert", "digit"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "flip" and data:
            data[at] = draw(st.integers(0, 255))
        elif kind == "cut":
            data = data[:at]
        elif kind == "repeat":
            span = data[at : at + draw(st.integers(1, 64))]
            data[at:at] = span * draw(st.integers(1, 4))
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "digit":  # numbers that overflow, go negative or become huge counts
            data[at:at] = draw(st.sampled_from([b"-", b"9" * 20, b"1e309", b"nan", b"-1", b"4294967295"]))
    return bytes(data)


def _read_once(reader, write) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = write(Path(tmp))
        start = time.perf_counter()
        try:
            reader(path)
        except InputError as exc:
            assert str(exc.path).startswith(tmp), f"the error does not name the file: {exc}"
        elapsed = time.perf_counter() - start
        assert elapsed < MAX_SECONDS, f"reading took {elapsed:.1f} s"


def _file(name: str, data: bytes):
    def write(tmp: Path) -> Path:
        (tmp / name).write_bytes(data)
        return tmp / name

    return write


READERS = {
    "bal": (read_bal, "problem.txt"),
    "ply_binary": (read_ply, "cloud.ply"),
    "ply_ascii": (read_ply, "cloud.ply"),
    "matching": (lambda p: read_matching_txt(p, image_sizes=[(800, 600)] * 5), "matching1.txt"),
    "transforms": (lambda p: read_transforms_json(p, image_size=(800, 800)), "transforms.json"),
}


@pytest.mark.parametrize("kind", list(READERS))
@FUZZ
@given(data=st.data())
def test_single_file_readers_raise_only_input_error(kind, data):
    reader, name = READERS[kind]
    blob = data.draw(st.one_of(mutated(SEEDS[kind]), st.binary(max_size=512)))
    _read_once(reader, _file(name, blob))


@pytest.mark.parametrize("kind", ["colmap_text", "colmap_binary"])
@FUZZ
@given(data=st.data())
def test_colmap_reader_raises_only_input_error(kind, data):
    files = dict(SEEDS[kind])
    victim = data.draw(st.sampled_from(sorted(files)))
    files[victim] = data.draw(st.one_of(mutated(files[victim]), st.binary(max_size=256)))

    def write(tmp: Path) -> Path:
        folder = tmp / "model"
        folder.mkdir()
        for name, blob in files.items():
            (folder / name).write_bytes(blob)
        return folder

    _read_once(read_model, write)


def test_the_seeds_themselves_read():
    """The mutations start from valid files (else the fuzzing would only test the first error)."""
    for kind, (reader, name) in READERS.items():
        with tempfile.TemporaryDirectory() as tmp:
            reader(_file(name, SEEDS[kind])(Path(tmp)))
    for kind in ("colmap_text", "colmap_binary"):
        with tempfile.TemporaryDirectory() as tmp:
            for n, blob in SEEDS[kind].items():
                (Path(tmp) / n).write_bytes(blob)
            assert read_model(tmp).num_points == 8
