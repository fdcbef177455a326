"""Middlebury *_par.txt camera files."""

import numpy as np
import pytest

from raybundle.errors import InputError, MissingInputError
from raybundle.io.middlebury import read_middlebury_par


def test_reads_the_temple_cameras(test_data):
    cams = read_middlebury_par(test_data / "middlebury_templeSparseRing" / "templeSR_par.txt")
    assert len(cams) == 16
    c = cams["templeSR0001.png"]
    np.testing.assert_allclose(c.K[0], [1520.4, 0.0, 302.32])
    R = c.cam_from_world.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("text, where", [("x\n", ":1"), ("1\na.png 1 2 3\n", ":2"),
                                         ("2\na.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 0 0\n", "announces 2"),
                                         ("1\na.png 1 0 0 0 1 0 0 0 1 1 1 1 1 1 1 1 1 1 0 0 0\n", "not a rotation")])
def test_malformed_files_name_the_line(tmp_path, text, where):
    path = tmp_path / "par.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=where):
        read_middlebury_par(path)


def test_missing_file(tmp_path):
    with pytest.raises(MissingInputError):
        read_middlebury_par(tmp_path / "nope.txt")
