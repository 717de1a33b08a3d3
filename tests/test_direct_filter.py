"""GgcmFilter: drops exactly the keypoints of the chosen classes and accounts for every one."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semantic_filter import GgcmError, GgcmFilter, extract_patches, ggcm_classes, ggcm_e


@pytest.fixture(scope="module")
def scene():
    """Half flat, half blurred noise, so patches of every class occur."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (240, 320), dtype=np.uint8), (0, 0), 1.5)
    img[:, :100] = 40
    img[100:140, :] = cv2.GaussianBlur(img[100:140, :], (0, 0), 4)
    pts = rng.uniform([0, 0], [319.4, 239.4], (800, 2)).astype(np.float32)
    return img, pts


@pytest.mark.parametrize("classes", [(6,), (5, 6), (1, 3), tuple(range(1, 7))])
def test_drops_exactly_the_chosen_classes(scene, classes):
    img, pts = scene
    cls = ggcm_classes(ggcm_e(extract_patches(img, pts), method="reference"))
    flt = GgcmFilter(classes)
    keep = flt.keep(img, pts, np.full(len(pts), 31, np.float32))
    assert keep.dtype == np.bool_ and keep.shape == (len(pts),)
    assert np.array_equal(keep, ~np.isin(cls, classes))
    stats = flt.stats()
    assert stats["class_counts"] == np.bincount(cls, minlength=7).tolist()
    assert sum(stats["class_counts"]) == len(pts)
    assert stats["dropped"] == int((~keep).sum()) == sum(stats["class_counts"][c] for c in classes)


def test_scene_has_every_class(scene):
    img, pts = scene
    assert GgcmFilter().stats() == {"class_counts": [0] * 7, "dropped": 0}  # before any frame
    flt = GgcmFilter()
    flt.keep(img, pts, np.zeros(len(pts), np.float32))
    assert all(c > 0 for c in flt.stats()["class_counts"])


def test_inputs_are_not_modified(scene):
    img, pts = scene
    img0, pts0 = img.copy(), pts.copy()
    sizes = np.full(len(pts), 31, np.float32)
    GgcmFilter((5, 6)).keep(img, pts, sizes)
    assert np.array_equal(img, img0) and np.array_equal(pts, pts0) and (sizes == 31).all()


def test_from_args_parses_command_line_strings():
    assert GgcmFilter.from_args({}).classes == (6,)
    assert GgcmFilter.from_args({"classes": "5,6"}).classes == (5, 6)
    assert GgcmFilter.from_args({"classes": "all"}).classes == (1, 2, 3, 4, 5, 6)
    flt = GgcmFilter.from_args({"classes": "all", "l": "25", "th": "0.3", "n": "41"})
    assert (flt.classes, flt.l, flt.th, flt.n) == ((1, 2, 3, 4, 5, 6, 7), 25, 0.3, 41)
    assert GgcmFilter.from_args({"l": "9"}).classes == (5,)  # the top class of l = 9


@pytest.mark.parametrize(
    "args, words",
    [
        ({"classes": "7"}, "1..6"),
        ({"classes": "0"}, "1..6"),
        ({"classes": "six"}, "classes"),
        ({"classes": ""}, "non-empty"),
        ({"l": "15"}, "perfect square"),
        ({"l": "x"}, "integers"),
        ({"th": "-1"}, "th"),
        ({"n": "5"}, "too small"),
        ({"clases": "6"}, "unknown argument"),
    ],
)
def test_bad_arguments_are_clear_value_errors(args, words):
    with pytest.raises(GgcmError) as info:
        GgcmFilter.from_args(args)
    assert isinstance(info.value, ValueError) and words in str(info.value)


def test_pyvslam_builds_it_through_the_hook(scene):
    filters = pytest.importorskip("pyvslam.filters")
    img, pts = scene
    flt = filters.make_filter("ggcm", {"classes": "5,6"})
    assert isinstance(flt, filters.KeypointFilter) and flt.name == "ggcm"
    mask = filters.validate_keep_mask(
        flt, flt.keep(img, pts, np.zeros(len(pts), np.float32)), len(pts)
    )
    assert mask.sum() == len(pts) - flt.stats()["dropped"]
    with pytest.raises(filters.FilterError):
        filters.make_filter("ggcm", {"classes": "9"})
