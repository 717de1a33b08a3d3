"""Semantic patches from RANSAC inliers: counts, class ratios and the on-disk format."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semantic_filter import GgcmError, PatchSet, collect_patches, ggcm_classes, ggcm_e
from semantic_filter.patches import RANSAC_SEED

KITTI07 = "KITTI/sequences/07/image_0"


def kitti_frames(shared_data, count):
    return [
        (i, cv2.imread(str(shared_data / KITTI07 / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE))
        for i in range(count)
    ]


def inlier_count(first, second):
    """The paper's recipe written out independently: ORB 2000, BF Hamming cross-check, F RANSAC."""
    orb = cv2.ORB_create(2000)
    k1, d1 = orb.detectAndCompute(first, None)
    k2, d2 = orb.detectAndCompute(second, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d1, d2)
    p1 = np.float32([k1[m.queryIdx].pt for m in matches])
    p2 = np.float32([k2[m.trainIdx].pt for m in matches])
    cv2.setRNGSeed(RANSAC_SEED)
    _, mask = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, 1.0, 0.99)
    return int(mask.sum())


def test_collect_patches_on_kitti07(shared_data):
    frames = kitti_frames(shared_data, 5)
    ps = collect_patches(iter(frames), every=2)  # pairs (0, 2) and (2, 4)
    expected = [inlier_count(frames[0][1], frames[2][1]), inlier_count(frames[2][1], frames[4][1])]
    assert len(ps) == sum(expected)
    assert np.bincount(ps.frame, minlength=3)[[0, 2]].tolist() == expected
    assert len(ps) > 500  # a KITTI pair has many hundreds of inliers
    ratios = ps.class_ratios()
    assert sorted(ratios) == [1, 2, 3, 4, 5, 6]
    assert sum(ratios.values()) == pytest.approx(1.0, abs=1e-12)
    # Each stored patch is the one around its keypoint, with its own count and class.
    assert np.array_equal(ggcm_e(ps.patches), ps.ggcm)
    assert np.array_equal(ggcm_classes(ps.ggcm), ps.cls)
    centre = np.rint(ps.xy[0]).astype(int)
    assert ps.patches[0, 16, 16] == frames[0][1][centre[1], centre[0]]


def test_class_ratios_exclude_class_zero():
    ps = PatchSet(
        frame=np.zeros(5, np.int64),
        xy=np.zeros((5, 2), np.float32),
        ggcm=np.array([0, 0, 16, 16, 5]),
        cls=np.array([0, 0, 6, 6, 2]),
        patches=np.zeros((5, 33, 33), np.uint8),
        n=33,
        l=16,
        th=0.25,
    )
    assert ps.class_ratios() == {1: 0.0, 2: 1 / 3, 3: 0.0, 4: 0.0, 5: 0.0, 6: 2 / 3}


def test_too_few_frames_give_an_empty_set():
    ps = collect_patches(iter([(0, np.zeros((60, 80), np.uint8))]))
    assert len(ps) == 0 and ps.patches.shape == (0, 33, 33)
    assert ps.class_ratios() == {c: 0.0 for c in range(1, 7)}


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    ggcm = rng.integers(0, 17, 40)
    ps = PatchSet(
        frame=rng.integers(0, 100, 40),
        xy=rng.uniform(0, 1000, (40, 2)).astype(np.float32),
        ggcm=ggcm,
        cls=ggcm_classes(ggcm),
        patches=rng.integers(0, 256, (40, 33, 33), dtype=np.uint8),
        n=33,
        l=16,
        th=0.25,
    )
    ps.save(tmp_path / "out")
    back = PatchSet.load(tmp_path / "out")
    for name in ("frame", "xy", "ggcm", "cls", "patches"):
        a, b = getattr(ps, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert (back.n, back.l, back.th) == (33, 16, 0.25)
    header = (tmp_path / "out" / "index.csv").read_text().splitlines()[0]
    assert header == "frame,x,y,ggcm,class"


def test_load_reports_the_bad_row(tmp_path):
    ps = PatchSet(
        frame=np.zeros(2, np.int64),
        xy=np.zeros((2, 2), np.float32),
        ggcm=np.zeros(2, np.int64),
        cls=np.zeros(2, np.int64),
        patches=np.zeros((2, 33, 33), np.uint8),
        n=33,
        l=16,
        th=0.25,
    )
    ps.save(tmp_path)
    index = tmp_path / "index.csv"
    index.write_text(index.read_text().replace("0,0.0,0.0,0,0\n", "0,zero,0.0,0,0\n", 1))
    with pytest.raises(GgcmError, match=r"index.csv:2"):
        PatchSet.load(tmp_path)
    (tmp_path / "meta.json").unlink()
    with pytest.raises(GgcmError, match="meta.json not found"):
        PatchSet.load(tmp_path)


def test_mismatched_lengths_are_rejected():
    with pytest.raises(GgcmError, match="xy"):
        PatchSet(
            frame=np.zeros(3, np.int64),
            xy=np.zeros((2, 2), np.float32),
            ggcm=np.zeros(3, np.int64),
            cls=np.zeros(3, np.int64),
            patches=np.zeros((3, 33, 33), np.uint8),
            n=33,
            l=16,
            th=0.25,
        )
