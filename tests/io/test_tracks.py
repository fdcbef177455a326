"""Tests for raybundle.io.tracks.read_tracks: the three formats agree, NaN becomes the mask, errors name the file."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from raybundle.errors import InputError, MissingInputError
from raybundle.io.tracks import TrackMatrix, read_tracks


def stacked(frames: int = 4, points: int = 6, seed: int = 0) -> np.ndarray:
    w = np.random.default_rng(seed).uniform(0, 500, (2 * frames, points))
    w[1, 2] = np.nan  # u of point 2 in frame 1
    w[frames + 3, 5] = np.nan  # v of point 5 in frame 3
    return w


def expected_mask(frames: int = 4, points: int = 6) -> np.ndarray:
    mask = np.ones((frames, points), bool)
    mask[1, 2] = mask[3, 5] = False
    return mask


def check(tracks: TrackMatrix, w: np.ndarray, offset: float = 0.0) -> None:
    mask = expected_mask()
    assert isinstance(tracks, TrackMatrix) and tracks.w.shape == (8, 6) and tracks.mask.shape == (4, 6)
    assert (tracks.num_frames, tracks.num_points, tracks.complete) == (4, 6, False)
    np.testing.assert_array_equal(tracks.mask, mask)
    both = np.vstack([mask, mask])
    np.testing.assert_allclose(tracks.w[both], w[both] - offset)
    assert np.isnan(tracks.w[~both]).all()  # a half-missing entry is missing as a whole


def test_read_mat_subtracts_matlab_origin(tmp_path):
    w = stacked()
    scipy.io.savemat(tmp_path / "t.mat", {"Xs": w[:4], "Ys": w[4:]})
    check(read_tracks(tmp_path / "t.mat"), w, offset=1.0)
    check(read_tracks(tmp_path / "t.mat", one_based=False), w)


@pytest.mark.parametrize("layout", ["stacked", "fp2"])
def test_read_npy(tmp_path, layout):
    w = stacked()
    arr = w if layout == "stacked" else np.stack([w[:4], w[4:]], axis=-1)
    np.save(tmp_path / "t.npy", arr)
    check(read_tracks(tmp_path / "t.npy"), w)
    check(read_tracks(tmp_path / "t.npy", one_based=True), w, offset=1.0)


def test_read_txt(tmp_path):
    w = stacked()
    body = "\n".join(" ".join(repr(float(v)) for v in row) for row in w)
    (tmp_path / "t.txt").write_text(f"# u rows then v rows\n\n{body}\n")
    check(read_tracks(tmp_path / "t.txt"), w)


def test_read_hotel(test_data):
    path = test_data / "cmu_hotel_tracked_points" / "point_trajectory.mat"
    tracks = read_tracks(path)
    raw = scipy.io.loadmat(path)
    assert tracks.w.shape == (102, 491) and tracks.complete
    np.testing.assert_array_equal(tracks.w, np.vstack([raw["Xs"], raw["Ys"]]) - 1)
    assert 0 <= tracks.w[:51].min() and tracks.w[:51].max() < 512 and tracks.w[51:].max() < 480  # inside the image


@pytest.mark.parametrize(("name", "content", "message"), [
    ("t.txt", "1 2 3\n4 5\n", r"t\.txt:2: 2 values, but the first row has 3"),
    ("t.txt", "1 2\n3 x\n", r"t\.txt:2: not a number: 'x'"),
    ("t.txt", "1 2\n3 4\n5 6\n", r"t\.txt: expected a \(2F, P\) matrix"),
    ("t.txt", "# nothing\n", r"t\.txt: no data rows"),
    ("t.txt", "1 inf\n3 4\n", r"t\.txt: infinite value"),
    ("t.csv", "1,2\n", r"t\.csv: unknown track format '\.csv'"),
    ("t.mat", "not a mat file", r"t\.mat: not a readable MATLAB file"),
    ("t.mat", "MATLAB 5.0 MAT-file " + "x" * 200, r"t\.mat: not a readable MATLAB file"),
    ("t.npy", "garbage", r"t\.npy: not a readable \.npy array"),
])
def test_read_tracks_bad_files(tmp_path, name, content, message):
    (tmp_path / name).write_text(content)
    with pytest.raises(InputError, match=message):
        read_tracks(tmp_path / name)


def test_read_tracks_bad_arrays(tmp_path):
    scipy.io.savemat(tmp_path / "xs.mat", {"Xs": np.zeros((3, 4))})
    with pytest.raises(InputError, match=r"xs\.mat: missing variable\(s\) Ys"):
        read_tracks(tmp_path / "xs.mat")
    scipy.io.savemat(tmp_path / "mis.mat", {"Xs": np.zeros((3, 4)), "Ys": np.zeros((3, 5))})
    with pytest.raises(InputError, match=r"mis\.mat: Xs and Ys must be 2-D of equal shape"):
        read_tracks(tmp_path / "mis.mat")
    scipy.io.savemat(tmp_path / "str.mat", {"Xs": "abc", "Ys": "abc"})
    with pytest.raises(InputError, match=r"str\.mat: Xs must be a real numeric array"):
        read_tracks(tmp_path / "str.mat")
    np.save(tmp_path / "a.npy", np.zeros((3, 4, 3)))
    with pytest.raises(InputError, match=r"a\.npy: expected shape \(2F, P\) or \(F, P, 2\)"):
        read_tracks(tmp_path / "a.npy")
    np.save(tmp_path / "odd.npy", np.zeros((3, 4)))
    with pytest.raises(InputError, match=r"odd\.npy: expected a \(2F, P\) matrix"):
        read_tracks(tmp_path / "odd.npy")
    with pytest.raises(MissingInputError, match=r"nope\.mat: no such file"):
        read_tracks(tmp_path / "nope.mat")
