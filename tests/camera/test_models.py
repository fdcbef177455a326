"""Tests for raybundle.camera.models: the CAMERA_MODELS registry, COLMAP names/ids/param order, and Camera."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.camera.models import (
    CAMERA_MODELS,
    GENERAL_PARAMS,
    CameraModel,
    camera_model_from_colmap_id,
    get_camera_model,
)

# COLMAP's src/colmap/sensor/models.h: model name -> (model id, parameter names in order).
COLMAP = {
    "SIMPLE_PINHOLE": (0, ("f", "cx", "cy")),
    "PINHOLE": (1, ("fx", "fy", "cx", "cy")),
    "SIMPLE_RADIAL": (2, ("f", "cx", "cy", "k")),
    "RADIAL": (3, ("f", "cx", "cy", "k1", "k2")),
    "OPENCV": (4, ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")),
}

# Which general parameter (fx, fy, cx, cy, k1, k2, p1, p2) each model parameter drives, written out by hand.
DRIVES = {
    "SIMPLE_PINHOLE": {"f": ("fx", "fy"), "cx": ("cx",), "cy": ("cy",)},
    "PINHOLE": {"fx": ("fx",), "fy": ("fy",), "cx": ("cx",), "cy": ("cy",)},
    "SIMPLE_RADIAL": {"f": ("fx", "fy"), "cx": ("cx",), "cy": ("cy",), "k": ("k1",)},
    "RADIAL": {"f": ("fx", "fy"), "cx": ("cx",), "cy": ("cy",), "k1": ("k1",), "k2": ("k2",)},
    "OPENCV": {n: (n,) for n in GENERAL_PARAMS},
    "BAL": {"f": ("fx", "fy"), "k1": ("k1",), "k2": ("k2",)},
}


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(4242)


# ---------------------------------------------------------------- registry


def test_registry_holds_colmap_models_and_bal():
    assert set(CAMERA_MODELS) == {*COLMAP, "BAL"}
    for name, model in CAMERA_MODELS.items():
        assert isinstance(model, CameraModel)
        assert model.name == name


@pytest.mark.parametrize("name", sorted(COLMAP))
def test_colmap_ids_and_param_order(name):
    colmap_id, params = COLMAP[name]
    model = get_camera_model(name)
    assert model.colmap_id == colmap_id
    assert model.param_names == params
    assert model.num_params == len(params)


def test_bal_model():
    model = get_camera_model("BAL")
    assert model.param_names == ("f", "k1", "k2")
    assert model.num_params == 3
    assert model.colmap_id < 0  # COLMAP has no BAL model


def test_get_camera_model_unknown_name_lists_known():
    with pytest.raises(ValueError, match="unknown camera model") as info:
        get_camera_model("FISHEYE_NOPE")
    for name in CAMERA_MODELS:
        assert name in str(info.value)


def test_get_camera_model_is_case_sensitive():
    with pytest.raises(ValueError, match="unknown camera model"):
        get_camera_model("opencv")


@pytest.mark.parametrize("name", sorted(COLMAP))
def test_colmap_id_round_trip(name):
    model = get_camera_model(name)
    assert camera_model_from_colmap_id(model.colmap_id) is model
    assert camera_model_from_colmap_id(COLMAP[name][0]).name == name


@pytest.mark.parametrize("colmap_id", [5, 6, 7, 8, 9, 10, 11, 99, -2])
def test_colmap_id_unsupported(colmap_id):
    # 5 OPENCV_FISHEYE, 6 FULL_OPENCV, 7 FOV, 8 SIMPLE_RADIAL_FISHEYE, ... are not implemented.
    with pytest.raises(ValueError, match=str(colmap_id)):
        camera_model_from_colmap_id(colmap_id)


def test_colmap_id_minus_one_is_not_a_colmap_model():
    with pytest.raises(ValueError):
        camera_model_from_colmap_id(-1)


# ---------------------------------------------------------------- expand


@pytest.mark.parametrize("name", sorted(CAMERA_MODELS))
def test_expand_shape_and_mapping(name, rng):
    model = get_camera_model(name)
    expand = model.expand
    assert expand.shape == (8, model.num_params)
    params = rng.uniform(1.0, 2.0, size=model.num_params)
    want = np.zeros(8)
    for k, pname in enumerate(model.param_names):
        for g in DRIVES[name][pname]:
            want[GENERAL_PARAMS.index(g)] = params[k]
    np.testing.assert_array_equal(expand @ params, want)
    # every model parameter drives at least one general parameter, and each general one has one source at most
    assert np.all(expand.sum(axis=0) >= 1)
    assert np.all(expand.sum(axis=1) <= 1)


@pytest.mark.parametrize("name", sorted(CAMERA_MODELS))
def test_focal_indices(name):
    model = get_camera_model(name)
    want = [i for i, n in enumerate(model.param_names) if n in ("f", "fx", "fy")]
    assert model.focal_indices() == want
    assert len(want) == (2 if name in ("PINHOLE", "OPENCV") else 1)


# ---------------------------------------------------------------- Camera


@pytest.mark.parametrize("name", sorted(CAMERA_MODELS))
def test_camera_accepts_right_param_count(name):
    k = get_camera_model(name).num_params
    source = [1, 2, 3, 4, 5, 6, 7, 8][:k]
    cam = Camera(name, source, 640, 480)
    assert cam.params.dtype == np.float64
    assert cam.params.shape == (k,)
    np.testing.assert_array_equal(cam.params, np.arange(1, k + 1))


def test_camera_copies_params():
    source = np.array([500.0, 320.0, 240.0])
    cam = Camera("SIMPLE_PINHOLE", source)
    source[0] = 1.0
    assert cam.params[0] == 500.0


@pytest.mark.parametrize("name", sorted(CAMERA_MODELS))
@pytest.mark.parametrize("delta", [-1, 1])
def test_camera_wrong_param_count(name, delta):
    k = get_camera_model(name).num_params
    with pytest.raises(ValueError, match=f"takes {k} parameters"):
        Camera(name, np.ones(k + delta))


def test_camera_params_must_be_flat():
    with pytest.raises(ValueError, match="parameters"):
        Camera("SIMPLE_PINHOLE", np.ones((1, 3)))
    with pytest.raises(ValueError, match="parameters"):
        Camera("SIMPLE_PINHOLE", 1.0)


def test_camera_unknown_model():
    with pytest.raises(ValueError, match="unknown camera model"):
        Camera("NOPE", np.ones(3))
