"""The RBE549 matching-file reader on the Unity Hall data and on malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import InputError
from raybundle.io.matching_txt import read_matching_folder, read_matching_txt

UNITY = "wpi_rbe549_p3data_unityhall"


def test_reads_unity_hall_matching1(test_data):
    pairs = read_matching_txt(test_data / UNITY / "matching1.txt")
    assert set(pairs) == {(1, 2), (1, 3), (1, 4), (1, 5)}
    lines = (test_data / UNITY / "matching1.txt").read_text().splitlines()[1:]
    assert sum(int(line.split()[0]) - 1 for line in lines if line.strip()) == sum(len(p) for p in pairs.values())
    first = lines[0].split()  # "2 255 255 255 5.08304 116.978 3 49.0748 166.783"
    p13 = pairs[(1, 3)]
    np.testing.assert_allclose(p13.xy1[0], [float(first[4]), float(first[5])])
    np.testing.assert_allclose(p13.xy2[0], [float(first[7]), float(first[8])])
    assert p13.colors[0].tolist() == [255, 255, 255] and p13.colors.dtype == np.uint8
    for p in pairs.values():
        assert p.xy1.shape == p.xy2.shape == (len(p), 2)
        assert np.all((p.xy1 >= -1) & (p.xy1 <= 801)) and np.all((p.xy2 >= -1) & (p.xy2 <= 801))


def test_reads_the_whole_folder(test_data):
    pairs = read_matching_folder(test_data / UNITY)
    assert all(i < j for i, j in pairs)
    assert {i for i, _ in pairs} == {1, 2, 3, 4}
    assert len(pairs) == 10  # every pair of the five images


def write(tmp_path, text, name="matching2.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("2 1 2 3 4 5 3 6 7\n", r":1: expected a header 'nFeatures: N'"),
        ("nFeatures: 2\n2 1 2 3 4 5 3 6\n", r":2: a feature seen in 2 images needs 9 values .* found 8"),
        ("nFeatures: 2\n2 1 2 3 4 x 3 6 7\n", r":2: expected a number, found 'x'"),
        ("nFeatures: 2\n2 1 2 3 4 nan 3 6 7\n", r":2: non-finite value"),
        ("nFeatures: 2\n2 1 2 300 4 5 3 6 7\n", r":2: colour .* is not three integers in 0..255"),
        ("nFeatures: 2\n2 1 2 3 4 5 2 6 7\n", r":2: image id '2' must be an integer ≥ 1 other than 2"),
        ("nFeatures: 2\n1 1 2 3 4 5\n", r":2: expected the number of images"),
    ],
)
def test_malformed_files_name_the_line(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        read_matching_txt(write(tmp_path, text))


def test_missing_file_and_bad_name(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_matching_txt(tmp_path / "matching9.txt")
    with pytest.raises(InputError, match=r"matchingI\.txt"):
        read_matching_txt(write(tmp_path, "nFeatures: 0\n", name="pairs.txt"))
    assert read_matching_txt(write(tmp_path, "nFeatures: 0\n", name="pairs.txt"), image_id=1) == {}
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no matching"):
        read_matching_folder(tmp_path / "empty")
