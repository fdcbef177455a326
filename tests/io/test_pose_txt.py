"""Tests for raybundle.io.pose_txt: round trip, COLMAP's quaternion order checked against scipy, bad files."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io.pose_txt import read_pose_txt, write_pose_txt


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    poses = {f"a/{i}.jpg": Rigid3(Rotation.random(random_state=i).as_matrix(), rng.normal(size=3)) for i in range(5)}
    write_pose_txt(tmp_path / "p.txt", poses)
    back = read_pose_txt(tmp_path / "p.txt")
    assert sorted(back) == sorted(poses)
    for k, p in poses.items():
        assert np.allclose(back[k].rotation, p.rotation, atol=1e-15) and np.array_equal(back[k].translation,
                                                                                         p.translation)


def test_quaternion_is_w_first(tmp_path):
    q = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_quat()  # scipy: x, y, z, w
    (tmp_path / "p.txt").write_text(f"# comment\n\nimg {q[3]} {q[0]} {q[1]} {q[2]} 1 2 3\n")
    pose = read_pose_txt(tmp_path / "p.txt")["img"]
    assert np.allclose(pose.rotation, Rotation.from_quat(q).as_matrix()) and np.array_equal(pose.translation, [1, 2, 3])


@pytest.mark.parametrize(
    "content, match",
    [
        ("a 1 0 0 0 1 2\n", "8 fields"),
        ("a 1 0 0 0 1 2 x\n", "non-numeric"),
        ("a 0 0 0 0 1 2 3\n", "zero quaternion"),
        ("a 1 0 0 0 1 2 inf\n", "non-finite"),
        ("a 1 0 0 0 1 2 3\na 1 0 0 0 1 2 3\n", "twice"),
    ],
)
def test_bad_files(tmp_path, content, match):
    path = tmp_path / "p.txt"
    path.write_text("# header\n" + content)
    with pytest.raises(InputError, match=match) as info:
        read_pose_txt(path)
    assert info.value.line == content.count("\n") + 1 and str(path) in str(info.value)
    with pytest.raises(MissingInputError):
        read_pose_txt(tmp_path / "none.txt")
    with pytest.raises(ValueError, match="whitespace"):
        write_pose_txt(tmp_path / "w.txt", {"a b": Rigid3.identity()})
