"""Tests for raybundle.robust.loss: Loss, Loss.parse, LOSSES and ρ, ρ', ρ'' of every loss (Ceres's definitions)."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.robust.loss import LOSSES, Loss

NAMES = sorted(LOSSES)
SCALES = [0.3, 1.0, 2.5, 10.0]


def ceres_rho(name: str, a: float, s: np.ndarray) -> np.ndarray:
    """ρ(s) as Ceres defines each loss (ceres/loss_function.h), with b = a²."""
    b = a * a
    if name == "trivial":
        return s.copy()
    if name == "huber":
        return np.where(s <= b, s, 2.0 * a * np.sqrt(s) - b)
    if name == "soft_l1":
        return 2.0 * b * (np.sqrt(1.0 + s / b) - 1.0)
    if name == "cauchy":
        return b * np.log1p(s / b)
    if name == "arctan":
        return a * np.arctan2(s, a)
    if name == "tukey":
        return np.where(s <= b, b / 3.0 * (1.0 - (1.0 - s / b) ** 3), b / 3.0)
    raise AssertionError(name)


def loss_scale_cases():
    for name in NAMES:
        for a in SCALES:
            yield pytest.param(name, a, id=f"{name}-{a}")


def s_grid(a: float) -> np.ndarray:
    """Squared norms from 1e-3·a² to 1e2·a², away from the kink at s = a² (Huber, Tukey)."""
    s = a * a * np.logspace(-3.0, 2.0, 61)
    return s[np.abs(s / (a * a) - 1.0) > 1e-2]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(99)


# ---------------------------------------------------------------- evaluate: shapes and values


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("n", [0, 1, 100])
def test_evaluate_shapes(name, n, rng):
    s = rng.uniform(0.0, 10.0, size=n)
    out = Loss(name, 1.5).evaluate(s)
    assert len(out) == 3
    for arr in out:
        assert arr.shape == (n,)
        assert arr.dtype == np.float64
        assert np.all(np.isfinite(arr))


def test_evaluate_keeps_input_shape(rng):
    s = rng.uniform(0.0, 4.0, size=(3, 4))
    rho, d1, d2 = Loss("cauchy", 1.0).evaluate(s)
    assert rho.shape == d1.shape == d2.shape == (3, 4)
    flat = Loss("cauchy", 1.0).evaluate(s.ravel())
    np.testing.assert_array_equal(rho.ravel(), flat[0])
    scalar = Loss("cauchy", 1.0).evaluate(2.0)
    assert all(np.shape(v) == () for v in scalar)
    np.testing.assert_allclose(scalar[0], np.log(3.0), rtol=1e-15)


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_rho_matches_ceres_definition(name, a):
    s = np.concatenate([[0.0], s_grid(a), [a * a]])
    rho, _, _ = Loss(name, a).evaluate(s)
    np.testing.assert_allclose(rho, ceres_rho(name, a, s), rtol=1e-13, atol=1e-15 * a * a)


# ---------------------------------------------------------------- derivatives


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_rho1_matches_finite_differences_of_rho(name, a):
    loss = Loss(name, a)
    s = s_grid(a)
    h = 1e-5 * s
    _, d1, _ = loss.evaluate(s)
    fd = (loss.evaluate(s + h)[0] - loss.evaluate(s - h)[0]) / (2.0 * h)
    np.testing.assert_allclose(fd, d1, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_rho2_matches_finite_differences_of_rho1(name, a):
    loss = Loss(name, a)
    s = s_grid(a)
    h = 1e-4 * s  # ρ' ≈ 1 while ρ'' is small: a wider step keeps round-off below the tolerance
    _, _, d2 = loss.evaluate(s)
    fd = (loss.evaluate(s + h)[1] - loss.evaluate(s - h)[1]) / (2.0 * h)
    # Central differences of ρ' (≈ 1) lose about eps/h to round-off, whatever the size of ρ''.
    assert np.all(np.abs(fd - d2) <= 1e-6 * np.abs(d2) + 1e-10 / (a * a) + 4e-16 / h)


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_near_zero_is_least_squares(name, a):
    s = a * a * np.array([0.0, 1e-12, 1e-10, 1e-8])
    rho, d1, _ = Loss(name, a).evaluate(s)
    # atol: soft_l1, Cauchy and Tukey compute ρ from 1 + s/a² (as Ceres does), so ρ carries ~eps·a² of round-off
    np.testing.assert_allclose(rho, s, rtol=1e-7, atol=1e-15 * a * a)
    np.testing.assert_allclose(d1, 1.0, rtol=0.0, atol=1e-7)
    assert rho[0] == 0.0
    assert d1[0] == 1.0


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_rho_monotone_non_decreasing(name, a):
    s = a * a * np.concatenate([[0.0], np.logspace(-4.0, 4.0, 400)])
    rho, d1, _ = Loss(name, a).evaluate(s)
    assert np.all(np.diff(rho) >= 0.0)
    assert np.all(d1 >= 0.0)
    assert np.all(d1 <= 1.0)  # every loss down-weights, never up-weights
    assert np.all(rho <= s * (1.0 + 1e-15))  # ρ(s) <= s: robust losses grow at most like least squares


@pytest.mark.parametrize(("name", "a"), list(loss_scale_cases()))
def test_continuous_at_scale(name, a):
    b = a * a
    eps = 1e-9 * b
    rho, d1, _ = Loss(name, a).evaluate(np.array([b - eps, b, b + eps]))
    np.testing.assert_allclose(rho, rho[1], rtol=1e-8)
    np.testing.assert_allclose(d1, d1[1], rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("a", SCALES)
def test_huber_is_least_squares_below_scale(a):
    s = a * a * np.linspace(0.0, 1.0, 50)
    rho, d1, d2 = Loss("huber", a).evaluate(s)
    np.testing.assert_array_equal(rho, s)
    np.testing.assert_array_equal(d1, 1.0)
    np.testing.assert_array_equal(d2, 0.0)
    big = a * a * np.array([1.5, 4.0, 100.0])
    rho, d1, _ = Loss("huber", a).evaluate(big)
    np.testing.assert_allclose(rho, 2.0 * a * np.sqrt(big) - a * a, rtol=1e-14)
    np.testing.assert_allclose(d1, a / np.sqrt(big), rtol=1e-14)


@pytest.mark.parametrize("a", SCALES)
def test_tukey_constant_beyond_scale(a):
    b = a * a
    s = b * np.array([1.0 + 1e-12, 1.01, 2.0, 10.0, 1e6])
    rho, d1, d2 = Loss("tukey", a).evaluate(s)
    np.testing.assert_array_equal(rho, b / 3.0)
    np.testing.assert_array_equal(d1, 0.0)
    np.testing.assert_array_equal(d2, 0.0)
    rho_at, d1_at, _ = Loss("tukey", a).evaluate(np.array([b]))
    np.testing.assert_allclose(rho_at, b / 3.0, rtol=1e-15)
    assert d1_at[0] == 0.0


def test_trivial_is_identity(rng):
    s = rng.uniform(0.0, 100.0, size=20)
    rho, d1, d2 = Loss().evaluate(s)
    np.testing.assert_array_equal(rho, s)
    np.testing.assert_array_equal(d1, 1.0)
    np.testing.assert_array_equal(d2, 0.0)


@pytest.mark.parametrize("name", [n for n in NAMES if n != "trivial"])
def test_larger_scale_is_less_robust(name):
    s = np.array([4.0, 25.0, 100.0])
    d1_small = Loss(name, 1.0).evaluate(s)[1]
    d1_large = Loss(name, 3.0).evaluate(s)[1]
    assert np.all(d1_large >= d1_small)
    assert d1_large[0] > d1_small[0]


# ---------------------------------------------------------------- Loss construction and parse


def test_registry_names():
    assert set(LOSSES) == {"trivial", "huber", "soft_l1", "cauchy", "arctan", "tukey"}
    assert len(set(LOSSES.values())) == len(LOSSES)
    for name, kernel_id in LOSSES.items():
        assert Loss(name, 1.0).kernel_id == kernel_id


def test_default_is_trivial():
    assert Loss() == Loss("trivial", 1.0)


def test_unknown_name_lists_known():
    with pytest.raises(ValueError, match="unknown loss") as info:
        Loss("nope", 1.0)
    for name in LOSSES:
        assert name in str(info.value)


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan, np.inf])
def test_bad_scale(scale):
    with pytest.raises(ValueError, match="scale must be positive"):
        Loss("huber", scale)


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("trivial", Loss()),
        ("huber:2", Loss("huber", 2.0)),
        ("huber:1.0", Loss("huber", 1.0)),
        ("cauchy:0.5", Loss("cauchy", 0.5)),
        ("soft_l1:3e-1", Loss("soft_l1", 0.3)),
        ("arctan:10", Loss("arctan", 10.0)),
        ("tukey:4.685", Loss("tukey", 4.685)),
    ],
)
def test_parse_accepts(text, want):
    got = Loss.parse(text)
    assert got == want
    assert isinstance(got.scale, float)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("huber", "needs a scale"),
        ("huber:", "needs a scale"),
        ("huber:abc", "not a number"),
        ("nope:1", "unknown loss"),
        ("huber:-1", "scale must be positive"),
        ("huber:0", "scale must be positive"),
        ("huber:nan", "scale must be positive"),
        ("huber:inf", "scale must be positive"),
        ("", "needs a scale"),
    ],
)
def test_parse_rejects(text, match):
    with pytest.raises(ValueError, match=match):
        Loss.parse(text)
