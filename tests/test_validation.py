"""Tests for raybundle._validation: the shared scalar checks ``is_int`` and ``is_real``, and ``check_indices``."""

from __future__ import annotations

import fractions
import numbers

import numpy as np
import pytest

from raybundle._validation import is_int, is_real

INTEGERS = [0, -3, 2**70, np.int8(5), np.int64(-1), np.uint32(7)]
FLOATS = [0.5, -1e300, float("inf"), float("nan"), np.float32(2.5), np.float64(-0.0)]
NOT_NUMBERS = [True, False, np.bool_(True), None, "3", b"3", [1], np.array(3), np.array([1.0]), 1 + 2j,
               np.complex128(1.0), fractions.Fraction(1, 2)]


@pytest.mark.parametrize("value", INTEGERS)
def test_integers_are_int_and_real(value):
    assert is_int(value)
    assert is_real(value)


@pytest.mark.parametrize("value", FLOATS)
def test_floats_are_real_not_int(value):
    assert not is_int(value)
    assert is_real(value)


@pytest.mark.parametrize("value", NOT_NUMBERS)
def test_bools_arrays_and_others_are_neither(value):
    # bool is an int subclass in Python, and 0-d arrays behave like numbers, yet neither is a valid option value.
    assert not is_int(value)
    assert not is_real(value)


def test_against_the_numbers_tower():
    # An independent statement of the rule for the plain Python and numpy scalars: Integral / Real, minus bools.
    for value in INTEGERS + FLOATS + [True, np.bool_(False), 1 + 2j]:
        plain_bool = isinstance(value, bool | np.bool_)
        assert is_int(value) == (isinstance(value, numbers.Integral) and not plain_bool)
        assert is_real(value) == (isinstance(value, numbers.Real) and not plain_bool)


def test_check_indices_names_the_first_bad_entry_in_any_shape():
    from raybundle._validation import check_indices

    check_indices("pairs", np.array([[0, 1], [2, 3]]), 4)
    check_indices("empty", np.zeros((0, 2), dtype=int), 0)
    with pytest.raises(ValueError, match=r"^ids\[2\] = 5 is out of range \[0, 5\)$"):
        check_indices("ids", np.array([0, 4, 5, -1]), 5)
    with pytest.raises(ValueError, match=r"^pairs\[1, 0\] = -1 is out of range \[0, 4\)$"):
        check_indices("pairs", np.array([[0, 1], [-1, 3]]), 4)
