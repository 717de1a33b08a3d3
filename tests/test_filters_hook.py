"""The filter hook: building filters by name and validating what they return."""

import numpy as np
import pytest

from pyvslam.errors import FilterError
from pyvslam.filters import (
    KeepAll,
    KeypointFilter,
    make_filter,
    validate_detection_mask,
    validate_keep_mask,
)


class Halves:
    name = "halves"

    def __init__(self, side="left"):
        self.side = side

    def keep(self, image, points_xy, sizes):
        left = points_xy[:, 0] < image.shape[1] / 2
        return left if self.side == "left" else ~left


def test_none_and_keep_all():
    assert make_filter("none") is None
    assert make_filter(None) is None
    flt = make_filter("keep_all")
    assert isinstance(flt, KeepAll) and isinstance(flt, KeypointFilter)
    pts = np.zeros((7, 2), np.float32)
    assert flt.keep(np.zeros((4, 4), np.uint8), pts, np.ones(7, np.float32)).tolist() == [True] * 7


def test_module_class_with_args():
    flt = make_filter("tests.test_filters_hook:Halves", {"side": "right"})
    pts = np.array([[1, 1], [9, 1]], np.float32)
    assert flt.keep(np.zeros((10, 10), np.uint8), pts, np.ones(2)).tolist() == [False, True]


@pytest.mark.parametrize(
    "spec,args,match",
    [
        ("nonsense", None, "unknown filter 'nonsense'"),
        ("no_such_module_xyz:Thing", None, "cannot import module"),
        ("tests.test_filters_hook:Nope", None, "has no 'Nope'"),
        ("tests.test_filters_hook:Halves", {"colour": "red"}, "bad arguments"),
        ("none", {"a": "1"}, "takes no arguments"),
    ],
)
def test_bad_filters_are_clear_errors(spec, args, match):
    with pytest.raises(FilterError, match=match):
        make_filter(spec, args)


def test_keep_mask_validation_names_the_filter():
    flt = Halves()
    assert validate_keep_mask(flt, np.ones(3, bool), 3).all()
    for bad in (np.ones(3, np.uint8), np.ones(4, bool), np.ones((3, 1), bool), None):
        with pytest.raises(FilterError, match="filter 'halves' returned"):
            validate_keep_mask(flt, bad, 3)


def test_detection_mask_validation():
    flt = Halves()
    assert validate_detection_mask(flt, np.zeros((2, 3), np.uint8), (2, 3)).shape == (2, 3)
    with pytest.raises(FilterError, match="detection_mask returned float64"):
        validate_detection_mask(flt, np.zeros((2, 3)), (2, 3))
