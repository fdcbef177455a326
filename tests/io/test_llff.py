"""LLFF poses_bounds.npy (tests/data/llff_fern: the real fern file, 20 images)."""

import json
from pathlib import Path

import numpy as np
import pytest

from raybundle.errors import InputError, MissingInputError
from raybundle.io.llff import read_llff_poses
from raybundle.io.nerf import read_transforms_json

FERN = Path(__file__).resolve().parents[1] / "data" / "llff_fern" / "poses_bounds.npy"
NAMES = [f"image{k:03d}.png" for k in range(20)]


def test_reads_the_fern_rows():
    poses = read_llff_poses(FERN, NAMES)
    assert list(poses) == NAMES
    p = poses["image000.png"]
    assert p.camera.model == "SIMPLE_PINHOLE" and (p.camera.width, p.camera.height) == (504, 378)
    np.testing.assert_allclose(p.camera.params, [3260.526 / 8, 251.5, 188.5], atol=1e-3)
    assert (p.near, p.far) == pytest.approx((17.747, 78.257), abs=1e-3)
    full = read_llff_poses(FERN, NAMES, downscale=1)["image000.png"].camera
    assert (full.width, full.height) == (4032, 3024)
    np.testing.assert_allclose(full.params[0], 3260.526, atol=1e-3)


def test_matches_the_nerf_loaders_convention(tmp_path):
    """NeRF's load_llff_data turns a row into OpenGL axes [right, up, back] = [c1, −c0, c2]; written as a
    transforms.json and read back, that gives the same cam_from_world and camera as read_llff_poses."""
    rows = np.load(FERN)
    frames = []
    for name, row in zip(NAMES, rows, strict=True):
        m = row[:15].reshape(3, 5)
        c2w_gl = np.eye(4)
        c2w_gl[:3, :3] = np.column_stack([m[:, 1], -m[:, 0], m[:, 2]])
        c2w_gl[:3, 3] = m[:, 3]
        frames.append({"file_path": name, "transform_matrix": c2w_gl.tolist()})
    h, w, f = rows[0, 4:15:5] / 8
    doc = {"fl_x": f, "fl_y": f, "w": int(w), "h": int(h), "camera_model": "PINHOLE", "frames": frames}
    (tmp_path / "t.json").write_text(json.dumps(doc))
    nerf = read_transforms_json(tmp_path / "t.json")
    for name, pose in read_llff_poses(FERN, NAMES).items():
        np.testing.assert_allclose(pose.cam_from_world.rotation, nerf[name].cam_from_world.rotation, atol=1e-12)
        np.testing.assert_allclose(pose.cam_from_world.translation, nerf[name].cam_from_world.translation,
                                   atol=1e-9)
        fx, _, cx, cy = nerf[name].camera.params
        np.testing.assert_allclose(pose.camera.params, [fx, cx, cy], atol=1e-9)


def test_forward_facing_geometry():
    """Fern is a forward-facing capture: every optical axis within a few degrees of the mean, and the scene at
    the middle of the depth bounds, straight ahead of the mean camera, lies in front of and inside every image."""
    poses = list(read_llff_poses(FERN, NAMES).values())
    for p in poses:
        R = p.cam_from_world.rotation
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    axes = np.array([p.cam_from_world.rotation[2] for p in poses])
    mean_axis = axes.mean(axis=0) / np.linalg.norm(axes.mean(axis=0))
    assert np.degrees(np.arccos(axes @ mean_axis)).max() < 10
    centres = np.array([p.cam_from_world.inverse().translation for p in poses])
    target = centres.mean(axis=0) + 0.5 * (np.median([p.near for p in poses]) + np.median([p.far for p in poses])) \
        * mean_axis
    for p in poses:
        x = p.cam_from_world.apply(target)
        f, cx, cy = p.camera.params
        u, v = f * x[:2] / x[2] + [cx, cy]
        assert x[2] > p.near and 0 <= u < p.camera.width and 0 <= v < p.camera.height


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="20 rows for 19 image names"):
        read_llff_poses(FERN, NAMES[:19])
    with pytest.raises(InputError, match="repeated"):
        read_llff_poses(FERN, NAMES[:19] + NAMES[:1])
    with pytest.raises(ValueError, match="downscale"):
        read_llff_poses(FERN, NAMES, downscale=0)
    with pytest.raises(MissingInputError):
        read_llff_poses(tmp_path / "nope.npy", NAMES)
    (tmp_path / "text.npy").write_text("not numpy")
    with pytest.raises(InputError, match=r"cannot read as a \.npy array"):
        read_llff_poses(tmp_path / "text.npy", NAMES)
    rows = np.load(FERN)
    np.save(tmp_path / "short.npy", rows[:, :15])
    with pytest.raises(InputError, match=r"shape \(N, 17\)"):
        read_llff_poses(tmp_path / "short.npy", NAMES)
    for k, (col, value, match) in enumerate([(0, 2.0, "not a rotation"), (16, 1.0, "near < far"),
                                             (14, -1.0, "positive"), (3, np.nan, "not finite")]):
        bad = rows.copy()
        bad[4, col] = value
        np.save(tmp_path / f"bad{k}.npy", bad)
        with pytest.raises(InputError, match=rf"bad{k}\.npy: row 5 \(image004\.png\): .*{match}"):
            read_llff_poses(tmp_path / f"bad{k}.npy", NAMES)
