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


@pytest.mark.parametrize("stride", [16, 13])
def test_detection_mask_blanks_the_cells_whose_centre_patch_is_dropped(scene, stride):
    img, _ = scene
    flt = GgcmFilter((6,), stride=stride)
    mask = flt.detection_mask(img)
    assert mask.dtype == np.uint8 and mask.shape == img.shape
    h, w = img.shape
    n_dropped = 0
    for y0 in range(0, h, stride):
        for x0 in range(0, w, stride):
            centre = np.array([[min(x0 + stride // 2, w - 1), min(y0 + stride // 2, h - 1)]])
            cls = ggcm_classes(ggcm_e(extract_patches(img, centre), method="reference"))[0]
            cell = mask[y0 : y0 + stride, x0 : x0 + stride]
            assert (cell == (0 if cls == 6 else 255)).all(), (x0, y0, cls)
            n_dropped += cls == 6
    assert 0 < n_dropped < len(range(0, h, stride)) * len(range(0, w, stride))
    assert (mask[:, :90] == 255).all()  # the flat left part is never dropped


def test_detection_mask_spends_the_budget_off_the_texture(scene):
    from pyvslam.camera import Camera
    from pyvslam.config import VOConfig, override
    from pyvslam.odometry import VisualOdometry
    from pyvslam.types import Frame

    img, _ = scene
    cam = Camera(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
    frame = Frame(index=0, timestamp=0.0, image=img)

    def prepared(use_detection_mask):
        cfg = override(VOConfig(), {"features.use_detection_mask": use_detection_mask})
        return VisualOdometry(cam, cfg, keypoint_filter=GgcmFilter((6,))).prepare(frame)

    keep_only, masked = prepared(False), prepared(True)
    share_keep_only = keep_only.filter_stats["dropped"] / keep_only.n_detected
    share_masked = masked.filter_stats["dropped"] / masked.n_detected
    assert share_keep_only > 0.5  # most corners of this image are on its noise
    assert share_masked < 0.5 * share_keep_only  # detection kept off it: few left to drop
    assert len(masked.keypoints) > len(keep_only.keypoints)


def test_stride_must_be_a_positive_integer():
    assert GgcmFilter.from_args({"stride": "8"}).stride == 8
    for bad in (0, -4, 2.5, True):
        with pytest.raises(GgcmError, match="stride"):
            GgcmFilter(stride=bad)
    with pytest.raises(GgcmError, match="stride"):
        GgcmFilter.from_args({"stride": "wide"})
