"""The one-line shape check: which shapes pass, and the message of those that do not."""

import numpy as np
import pytest

from eetrack.shapes import check_shape, shape_text


class _Refused(ValueError):
    pass


def test_a_matching_shape_passes_and_returns_the_array():
    joints = np.zeros((4, 15, 3))
    assert check_shape(joints, ("T", 15, 3), "joints") is joints
    assert check_shape(np.zeros((2, 5, 5)), (2, "n", "n"), "sigma") is not None
    assert check_shape([[1.0, 2.0]], (1, 2), "a list", finite=True) == [[1.0, 2.0]]


@pytest.mark.parametrize("shape, expected, message", [
    ((4, 15), ("T", 15, 3), "joints must have shape (T, 15, 3), got (4, 15)"),
    ((4, 14, 3), ("T", 15, 3), "joints must have shape (T, 15, 3), got (4, 14, 3)"),
    ((2, 5, 4), (2, "n", "n"), "joints must have shape (2, n, n), got (2, 5, 4)"),
    ((3,), (4,), "joints must have shape (4,), got (3,)"),
])
def test_a_wrong_shape_is_one_line_naming_both(shape, expected, message):
    with pytest.raises(ValueError) as err:
        check_shape(np.zeros(shape), expected, "joints")
    assert str(err.value) == message


def test_where_finite_and_the_error_type():
    bad = np.zeros((15, 3))
    bad[2, 1] = np.nan
    with pytest.raises(_Refused, match=r"^x\.npz: joints must be finite with shape \(15, 3\), "
                                        r"got \(15, 3\)$"):
        check_shape(bad, (15, 3), "joints", where="x.npz", finite=True, error=_Refused)
    assert check_shape(bad, (15, 3), "joints") is bad  # NaN is fine without finite


def test_shape_text_writes_the_docstring_form():
    assert shape_text(("T", 15, 3)) == "(T, 15, 3)"
    assert shape_text((4,)) == "(4,)"
