"""Tests for raybundle.io.bal: real BAL files, the camera-convention conversion, round trips, bad files."""

from __future__ import annotations

import bz2
import hashlib
import pickle
from pathlib import Path

import numpy as np
import pytest

import raybundle.io.bal as bal
from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rotation import rotvec_to_matrix
from raybundle.io.bal import read_bal, write_bal
from raybundle.scene.bundle_problem import BundleProblem, Observations

# ladybug-49 is the README's sample (data/, bz2-compressed); the Dubrovnik subset is shipped in tests/data/bal.
LADYBUG = Path(__file__).resolve().parents[2] / "data" / "ladybug-49.txt.bz2"
LADYBUG_SHA256 = "96ca2845519d89d0727953d983427ab38a42c54991cd4d73e46a4221da3c61b4"  # of the text; see SOURCE.md
DUBROVNIK = Path(__file__).resolve().parents[1] / "data" / "bal" / "dubrovnik-3-7-pre.txt"


@pytest.fixture(scope="module")
def ladybug() -> BundleProblem:
    return read_bal(LADYBUG)


# ---------------------------------------------------------------- the BAL formula, straight from the raw file


def _raw_bal(path: Path):
    """Parse a BAL file (plain or .bz2) naively (independently of raybundle) into its raw arrays."""
    tok = (bz2.decompress(path.read_bytes()).decode() if path.suffix == ".bz2" else path.read_text()).split()
    c, p, m = (int(t) for t in tok[:3])
    obs = np.array(tok[3 : 3 + 4 * m], dtype=float).reshape(m, 4)
    cams = np.array(tok[3 + 4 * m : 3 + 4 * m + 9 * c], dtype=float).reshape(c, 9)
    pts = np.array(tok[3 + 4 * m + 9 * c :], dtype=float).reshape(p, 3)
    return obs[:, 0].astype(int), obs[:, 1].astype(int), obs[:, 2:], cams, pts


def _bal_formula_residuals(path: Path) -> np.ndarray:
    """(M, 2) predicted − observed with BAL's own model: P = R X + t, p = −P[:2]/P[2], f·d(|p|²)·p."""
    ci, pi, xy, cams, pts = _raw_bal(path)
    R = rotvec_to_matrix(cams[ci, :3])
    P = np.einsum("mij,mj->mi", R, pts[pi]) + cams[ci, 3:6]
    p = -P[:, :2] / P[:, 2:]
    r2 = np.sum(p * p, axis=1)
    f, k1, k2 = cams[ci, 6], cams[ci, 7], cams[ci, 8]
    return (f * (1 + k1 * r2 + k2 * r2 * r2))[:, None] * p - xy


def _our_residuals(problem: BundleProblem) -> np.ndarray:
    """(M, 2) predicted − observed in raybundle's convention: pc = R X + t, uv = f·d(r²)·pc[:2]/pc[2]."""
    obs = problem.observations
    cam = problem.image_camera[obs.image]
    R = rotvec_to_matrix(problem.cam_from_world[obs.image, :3])
    pc = np.einsum("mij,mj->mi", R, problem.points[obs.point]) + problem.cam_from_world[obs.image, 3:]
    n = pc[:, :2] / pc[:, 2:]
    r2 = np.sum(n * n, axis=1)
    params = np.array([c.params for c in problem.cameras])[cam]
    d = 1 + params[:, 1] * r2 + params[:, 2] * r2 * r2
    return (params[:, 0] * d)[:, None] * n - obs.xy


def _rms(res: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(res * res, axis=1))))


# ---------------------------------------------------------------------------------------------- real files


def test_read_ladybug_counts_and_shapes(ladybug):
    assert (ladybug.num_cameras, ladybug.num_points, ladybug.num_observations) == (49, 7776, 31843)
    assert ladybug.num_images == 49
    np.testing.assert_array_equal(ladybug.image_camera, np.arange(49))
    assert ladybug.cam_from_world.shape == (49, 6)
    assert ladybug.points.shape == (7776, 3)
    assert ladybug.observations.xy.shape == (31843, 2)
    assert ladybug.observations.sigma is None
    assert all(c.model == "BAL" and c.params.shape == (3,) for c in ladybug.cameras)
    # first observation line "0 0 -3.326500e+02 2.620900e+02": y flips sign
    np.testing.assert_array_equal(ladybug.observations.xy[0], [-332.65, -262.09])
    assert ladybug.observations.image[-1] == 48 and ladybug.observations.point[-1] == 7775


def test_ladybug_sample_is_the_bal_file():
    """data/ladybug-49.txt.bz2 decompresses to BAL's problem-49-7776-pre.txt byte for byte."""
    assert hashlib.sha256(bz2.decompress(LADYBUG.read_bytes())).hexdigest() == LADYBUG_SHA256


def test_read_ladybug_text_equals_bz2(tmp_path):
    text = tmp_path / "ladybug-49.txt"  # the same problem read from the text and from the bz2 file
    text.write_bytes(bz2.decompress(LADYBUG.read_bytes()))
    a, b = read_bal(text), read_bal(LADYBUG)
    assert (a.num_cameras, a.num_points, a.num_observations) == (49, 7776, 31843)
    np.testing.assert_array_equal(a.observations.xy, b.observations.xy)
    np.testing.assert_array_equal(a.points, b.points)


def test_read_dubrovnik_counts():
    problem = read_bal(DUBROVNIK)
    assert (problem.num_cameras, problem.num_points, problem.num_observations) == (3, 7, 19)
    np.testing.assert_array_equal(problem.observations.xy[0], [-385.99, -387.12])


@pytest.mark.parametrize(
    ("path", "rms", "median"),
    [(LADYBUG, 7.31, 1.48), (DUBROVNIK, 17.06, 11.25)],
    ids=["ladybug-49", "dubrovnik-3-7"],
)
def test_convention_matches_bal_formula(path, rms, median):
    res_bal = _bal_formula_residuals(path)
    problem = read_bal(path)
    res_ours = _our_residuals(problem)
    # Same projection, with v (and so its residual) flipped in sign.
    np.testing.assert_allclose(res_ours[:, 0], res_bal[:, 0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res_ours[:, 1], -res_bal[:, 1], rtol=0, atol=1e-8)
    assert _rms(res_ours) == pytest.approx(rms, abs=0.005)  # SOURCE.md: initial RMS / median error
    assert np.median(np.linalg.norm(res_ours, axis=1)) == pytest.approx(median, abs=0.005)


def test_points_lie_in_front_of_cameras_in_our_frame(ladybug):
    obs = ladybug.observations
    R = rotvec_to_matrix(ladybug.cam_from_world[obs.image, :3])
    z = np.einsum("mij,mj->mi", R, ladybug.points[obs.point])[:, 2] + ladybug.cam_from_world[obs.image, 5]
    assert np.mean(z > 0) > 0.99  # BAL looks down −z; ours looks down +z


def test_reads_bz2_by_suffix_and_by_magic(tmp_path, ladybug):
    packed = bz2.compress(DUBROVNIK.read_bytes())
    for name in ("d.txt.bz2", "d.txt"):  # the second has no .bz2 suffix: detected by the magic bytes
        (tmp_path / name).write_bytes(packed)
        problem = read_bal(tmp_path / name)
        np.testing.assert_array_equal(problem.points, read_bal(DUBROVNIK).points)


# ---------------------------------------------------------------------------------------------- round trips


def _assert_same_problem(a: BundleProblem, b: BundleProblem, rtol: float = 1e-12) -> None:
    assert (a.num_cameras, a.num_points, a.num_observations) == (
        b.num_cameras,
        b.num_points,
        b.num_observations,
    )
    scale = np.max(np.abs(a.cam_from_world[:, :3]))
    np.testing.assert_allclose(b.cam_from_world[:, :3], a.cam_from_world[:, :3], rtol=rtol, atol=rtol * scale)
    np.testing.assert_allclose(b.cam_from_world[:, 3:], a.cam_from_world[:, 3:], rtol=rtol)
    np.testing.assert_allclose(b.points, a.points, rtol=rtol)
    np.testing.assert_array_equal(b.observations.image, a.observations.image)
    np.testing.assert_array_equal(b.observations.point, a.observations.point)
    np.testing.assert_array_equal(b.observations.xy, a.observations.xy)
    np.testing.assert_array_equal(b.image_camera, a.image_camera)
    for ca, cb in zip(a.cameras, b.cameras, strict=True):
        assert cb.model == ca.model
        np.testing.assert_array_equal(cb.params, ca.params)


@pytest.mark.parametrize("name", ["out.txt", "out.txt.bz2"])
def test_round_trip(tmp_path, ladybug, name):
    path = tmp_path / name
    write_bal(path, ladybug)
    assert path.read_bytes().startswith(b"BZh") == name.endswith(".bz2")
    _assert_same_problem(ladybug, read_bal(path))
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_written_file_reproduces_raw_bal_values(tmp_path):
    write_bal(tmp_path / "d.txt", read_bal(DUBROVNIK))
    ci0, pi0, xy0, cams0, pts0 = _raw_bal(DUBROVNIK)
    ci1, pi1, xy1, cams1, pts1 = _raw_bal(tmp_path / "d.txt")
    np.testing.assert_array_equal(ci1, ci0)
    np.testing.assert_array_equal(pi1, pi0)
    np.testing.assert_array_equal(xy1, xy0)
    np.testing.assert_array_equal(pts1, pts0)
    np.testing.assert_allclose(cams1, cams0, rtol=1e-12, atol=1e-15)
    assert (tmp_path / "d.txt").read_text().splitlines()[0] == "3 7 19"


def _tiny_problem() -> BundleProblem:
    return BundleProblem(
        cameras=[Camera("BAL", [500.0, 1e-3, -2e-7]), Camera("BAL", [480.0, 0.0, 0.0])],
        image_camera=[0, 1],
        cam_from_world=[[0.1, -0.2, 0.3, 1.0, 2.0, 3.0], [3.0, 0.1, 0.0, -1.0, 0.5, 10.0]],
        points=[[0.1, 0.2, 5.0], [-1.0 / 3.0, 0.5, 7.0]],
        observations=Observations(
            image=[0, 1, 0], point=[0, 0, 1], xy=[[1.5, -2.25], [0.0, 1e-300], [3.0, 4.0]]
        ),
    )


def test_round_trip_is_exact_to_full_precision(tmp_path):
    problem = _tiny_problem()
    write_bal(tmp_path / "t.txt", problem)
    _assert_same_problem(problem, read_bal(tmp_path / "t.txt"))


def test_write_rejects_non_bal_camera(tmp_path):
    problem = _tiny_problem()
    problem.cameras[1] = Camera("SIMPLE_PINHOLE", [500.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"camera 1 has model 'SIMPLE_PINHOLE'; BAL files hold only 'BAL'"):
        write_bal(tmp_path / "t.txt", problem)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("image_camera", [[1, 0], [0, 0]])
def test_write_rejects_shared_or_permuted_cameras(tmp_path, image_camera):
    problem = _tiny_problem()
    problem.image_camera = np.array(image_camera)
    with pytest.raises(ValueError, match=r"one camera per image, so image_camera must be arange\(2\)"):
        write_bal(tmp_path / "t.txt", problem)


def test_write_rejects_more_images_than_cameras(tmp_path):
    p = _tiny_problem()
    poses = np.vstack([p.cam_from_world, p.cam_from_world[1]])
    problem = BundleProblem(p.cameras, [0, 1, 1], poses, p.points, p.observations)
    with pytest.raises(ValueError, match=r"got 3 images"):
        write_bal(tmp_path / "t.txt", problem)


def test_write_rejects_sigmas(tmp_path):
    problem = _tiny_problem()
    problem.observations.sigma = np.array([1.0, 2.0, 1.0])
    with pytest.raises(ValueError, match="cannot store observation sigmas"):
        write_bal(tmp_path / "t.txt", problem)


def test_failed_write_leaves_old_file_intact(tmp_path, monkeypatch):
    path = tmp_path / "t.txt"
    path.write_text("old contents\n")
    calls = []

    def failing_lines(values):
        calls.append(1)
        if len(calls) == 2:  # after the header, observations and cameras are written: fail on the points
            raise OSError("disk full")
        return "".join(f"{v!r}\n" for v in values.ravel().tolist())

    monkeypatch.setattr(bal, "_lines", failing_lines)
    with pytest.raises(OSError, match="disk full"):
        write_bal(path, _tiny_problem())
    assert path.read_text() == "old contents\n"
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]


def test_empty_problem_round_trips(tmp_path):
    (tmp_path / "e.txt").write_text("0 0 0\n")
    problem = read_bal(tmp_path / "e.txt")
    assert (problem.num_cameras, problem.num_points, problem.num_observations) == (0, 0, 0)
    write_bal(tmp_path / "f.txt", problem)
    assert (tmp_path / "f.txt").read_text() == "0 0 0\n"


# ---------------------------------------------------------------------------------------------- bad files

# 2 cameras, 3 points, 4 observations. Line 1: header; lines 2-5: observations; lines 6-14: camera 0,
# lines 15-23: camera 1 (one value per line); lines 24-32: points 0-2.
_GOOD = ["2 3 4", "0 0 1.0 2.0", "1 0 3.0 4.0", "0 1 5.0 6.0", "1 2 7.0 8.0"]
_GOOD += ["0.01", "0.02", "0.03", "0.1", "0.2", "-3.0", "500.0", "0.0", "0.0"] * 2
_GOOD += ["0.5", "0.25", "1.0", "-0.5", "0.1", "1.5", "0.0", "0.0", "2.0"]


def _write(tmp_path, lines, name="bad.txt") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n" if isinstance(lines, list) else lines)
    return path


def _edit(line: int, text: str) -> list[str]:
    """The good file with 1-based ``line`` replaced."""
    lines = list(_GOOD)
    lines[line - 1] = text
    return lines


def test_good_small_file_reads(tmp_path):
    problem = read_bal(_write(tmp_path, _GOOD))
    assert (problem.num_cameras, problem.num_points, problem.num_observations) == (2, 3, 4)
    np.testing.assert_array_equal(problem.observations.xy[3], [7.0, -8.0])
    np.testing.assert_array_equal(problem.cam_from_world[0, 3:], [0.1, -0.2, 3.0])


def test_free_layout_reads_the_same(tmp_path):
    """Values need only be whitespace-separated: one token per line, blank lines, CRLF."""
    tokens = " ".join(_GOOD).split()
    text = (
        "\r\n\n" + tokens[0] + " " + tokens[1] + " " + tokens[2] + "\r\n" + "\r\n".join(tokens[3:]) + "\r\n"
    )
    free = read_bal(_write(tmp_path, text))
    _assert_same_problem(read_bal(_write(tmp_path, _GOOD, "good.txt")), free)


@pytest.mark.parametrize("text", ["", "\n  \n\t\n"], ids=["empty", "blank"])
def test_empty_file(tmp_path, text):
    path = _write(tmp_path, text)
    with pytest.raises(
        InputError, match=r"bad\.txt: empty file: expected a header 'num_cameras num_points"
    ) as e:
        read_bal(path)
    assert e.value.line is None
    assert str(e.value) == f"{path}: {e.value.what}"


@pytest.mark.parametrize(("header", "found"), [("2 3", 2), ("2 3 4 5", 4)])
def test_header_wrong_number_of_fields(tmp_path, header, found):
    expected = r"bad\.txt:1: header: expected 3 fields 'num_cameras num_points num_observations', found "
    with pytest.raises(InputError, match=rf"{expected}{found}$"):
        read_bal(_write(tmp_path, _edit(1, header)))


def test_header_after_blank_lines_reports_its_line(tmp_path):
    with pytest.raises(InputError, match=r"bad\.txt:3: header: expected 3 fields"):
        read_bal(_write(tmp_path, ["", "", "2 3"]))


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ("2 3.5 4", "header: expected an integer num_points, found '3.5'"),
        ("x 3 4", "header: expected an integer num_cameras, found 'x'"),
        ("+-2 3 4", "header: expected an integer num_cameras, found '\\+-2'"),
        ("2 3 -4", "header: num_observations must be non-negative, found '-4'"),
    ],
)
def test_header_bad_counts(tmp_path, header, message):
    with pytest.raises(InputError, match=r"bad\.txt:1: " + message):
        read_bal(_write(tmp_path, _edit(1, header)))


def test_truncated_file(tmp_path):
    with pytest.raises(
        InputError,
        match=r"bad\.txt:30: truncated file: the header implies 46 values \(3 header, 4×4 observation, "
        r"9×2 camera and 3×3 point values\), found 44; the first missing value is point 2 y$",
    ):
        read_bal(_write(tmp_path, _GOOD[:-2]))


def test_truncated_in_camera_block(tmp_path):
    with pytest.raises(
        InputError, match=r"bad\.txt:16: truncated file: .* found 30; the first missing value is camera 1 r3$"
    ):
        read_bal(_write(tmp_path, _GOOD[:16]))


def test_extra_trailing_values(tmp_path):
    with pytest.raises(
        InputError,
        match=r"bad\.txt:33: unexpected value '9\.0' after the last point: "
        r"the header implies 46 values .*found 48$",
    ):
        read_bal(_write(tmp_path, [*_GOOD, "9.0", "10.0"]))


def test_non_numeric_value(tmp_path):
    with pytest.raises(InputError, match=r"bad\.txt:12: expected a number for camera 0 f, found 'abc'$") as e:
        read_bal(_write(tmp_path, _edit(12, "abc")))
    assert e.value.line == 12


def test_non_numeric_observation(tmp_path):
    with pytest.raises(InputError, match=r"bad\.txt:4: expected a number for observation 2 y, found '6\.0x'"):
        read_bal(_write(tmp_path, _edit(4, "0 1 5.0 6.0x")))


@pytest.mark.parametrize(
    ("line", "text", "message"),
    [
        (25, "nan", "non-finite value 'nan' for point 0 y"),
        (3, "1 0 inf 4.0", "non-finite value 'inf' for observation 1 x"),
        (17, "-Infinity", "non-finite value '-Infinity' for camera 1 r3"),
    ],
)
def test_non_finite_values(tmp_path, line, text, message):
    with pytest.raises(InputError, match=rf"bad\.txt:{line}: {message}$"):
        read_bal(_write(tmp_path, _edit(line, text)))


@pytest.mark.parametrize(
    ("line", "text", "message"),
    [
        (4, "2 1 5.0 6.0", r"observation 2: camera index 2 is out of range \[0, 2\)"),
        (3, "-1 0 3.0 4.0", r"observation 1: camera index -1 is out of range \[0, 2\)"),
        (5, "1 3 7.0 8.0", r"observation 3: point index 3 is out of range \[0, 3\)"),
    ],
)
def test_index_out_of_range(tmp_path, line, text, message):
    with pytest.raises(InputError, match=rf"bad\.txt:{line}: {message}$"):
        read_bal(_write(tmp_path, _edit(line, text)))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0.5 0 1.0 2.0", "expected an integer camera index, found '0.5'"),
        ("0 b 1.0 2.0", "point index, found 'b'"),
    ],
)
def test_non_integer_index(tmp_path, text, message):
    with pytest.raises(InputError, match=rf"bad\.txt:2: observation 0: .*{message}$"):
        read_bal(_write(tmp_path, _edit(2, text)))


def test_camera_without_observation(tmp_path):
    lines = _edit(3, "0 0 3.0 4.0")
    lines[4] = "0 2 7.0 8.0"  # camera 1 is now seen nowhere; its values start on line 15
    with pytest.raises(InputError, match=r"bad\.txt:15: camera 1 has no observation$"):
        read_bal(_write(tmp_path, lines))


def test_point_without_observation(tmp_path):
    with pytest.raises(InputError, match=r"bad\.txt:30: point 2 has no observation$"):
        read_bal(_write(tmp_path, _edit(5, "1 1 7.0 8.0")))


@pytest.mark.parametrize(("text", "found"), [("0 1 5.0", 3), ("0 1 5.0 6.0 7.0", 5)])
def test_observation_line_wrong_number_of_fields(tmp_path, text, found):
    with pytest.raises(
        InputError,
        match=rf"bad\.txt:4: observation 2 of 4: expected 4 fields 'camera_index point_index x y', "
        rf"found {found}$",
    ):
        read_bal(_write(tmp_path, _edit(4, text)))


def test_observation_lines_checked_after_blank_lines(tmp_path):
    lines = [*_GOOD[:3], "", *_edit(4, "0 1")[3:]]  # blank line 4, the short observation moves to line 5
    with pytest.raises(InputError, match=r"bad\.txt:5: observation 2 of 4: expected 4 fields .* found 2$"):
        read_bal(_write(tmp_path, lines))


def test_missing_file(tmp_path):
    path = tmp_path / "nope.txt"
    with pytest.raises(InputError, match=r"nope\.txt: no such file$") as e:
        read_bal(path)
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, MissingInputError)
    assert e.value.filename == str(path)


def test_directory_is_rejected(tmp_path):
    with pytest.raises(InputError, match="is a directory"):
        read_bal(tmp_path)


def test_corrupt_bz2(tmp_path):
    path = tmp_path / "bad.txt.bz2"
    path.write_bytes(b"BZh91AY&SY garbage")
    with pytest.raises(InputError, match=r"bad\.txt\.bz2: not a valid bz2 file"):
        read_bal(path)


def test_line_numbers_in_bz2_file(tmp_path):
    path = tmp_path / "bad.txt.bz2"
    path.write_bytes(bz2.compress(("\n".join(_edit(25, "nan")) + "\n").encode()))
    with pytest.raises(InputError, match=r"bad\.txt\.bz2:25: non-finite value 'nan' for point 0 y"):
        read_bal(path)


# ---------------------------------------------------------------------------------------------- InputError


def test_input_error_format_and_pickle():
    err = InputError("a/b.txt", "expected 3 fields", line=7)
    assert str(err) == "a/b.txt:7: expected 3 fields"
    assert (err.path, err.line, err.what) == ("a/b.txt", 7, "expected 3 fields")
    assert isinstance(err, ValueError)
    assert str(InputError(Path("c.txt"), "empty file")) == "c.txt: empty file"
    again = pickle.loads(pickle.dumps(err))
    assert (type(again), str(again), again.line) == (InputError, str(err), 7)
    missing = pickle.loads(pickle.dumps(MissingInputError("x.txt")))
    assert isinstance(missing, FileNotFoundError) and str(missing) == "x.txt: no such file"


def test_tiny_tokens_cost_bytes_not_objects(tmp_path):
    """A file of one-character tokens costs the reader about 12 bytes a token (its start and its value), not the
    ~60 of a Python string: 10 MB of bz2 could otherwise hold 120 MB of text and take 3 GB."""
    import tracemalloc

    m = 250_000  # observations of one point by one camera, every one a repeat: 1M tokens, 2 MB of text
    path = tmp_path / "tiny.txt"
    path.write_text(f"1 1 {m}\n" + "0 0 1 1\n" * m + "1 0 0 0 0 0 1 0 0\n0 0 1\n")
    tracemalloc.start()
    try:
        problem = read_bal(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(problem.observations.xy) == m
    tokens = 3 + 4 * m + 12
    assert peak < 40 * tokens, f"{peak / tokens:.0f} bytes a token"
