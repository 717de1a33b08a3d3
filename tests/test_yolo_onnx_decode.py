"""The runtime's pre/post-processing against hand-made truth (no model needed)."""

from __future__ import annotations

import numpy as np

from semantic_filter.yolo_onnx import decode, letterbox, nms


def test_letterbox_keeps_aspect_and_centres_with_grey():
    image = np.full((370, 1226), 7, dtype=np.uint8)
    boxed, gain, (left, top) = letterbox(image, 320)
    assert boxed.shape == (320, 320, 3)
    new_h = round(370 * 320 / 1226)  # 97: each side is rounded to whole pixels
    assert gain == (320 / 1226, new_h / 370)
    assert left == 0 and top == (320 - new_h) // 2
    assert (boxed[:top] == 114).all() and (boxed[top + new_h :] == 114).all()
    assert (boxed[top : top + new_h] == 7).all()


def test_nms_suppresses_overlaps_above_iou_only():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30], [0, 0, 10, 5]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    # box 1 overlaps box 0 with IoU 81/119 = 0.68; box 3 with IoU 0.5
    assert nms(boxes, scores, 0.7).tolist() == [0, 1, 2, 3]
    assert nms(boxes, scores, 0.6).tolist() == [0, 2, 3]
    assert nms(boxes, scores, 0.4).tolist() == [0, 2]


def test_decode_undoes_the_letterbox_and_is_classwise():
    image_shape = (370, 1226)
    gain, pad = (320 / 1226, 97 / 370), (0, 112)
    # Two anchors on the same box, different classes (both survive), one below conf, C = 3.
    out = np.zeros((1, 7, 4), np.float32)
    out[0, :4, 0] = [100, 160, 20, 10]
    out[0, 4:, 0] = [0.9, 0.1, 0.0]
    out[0, :4, 1] = [100, 160, 20, 10]
    out[0, 4:, 1] = [0.0, 0.0, 0.8]
    out[0, :4, 2] = [101, 160, 20, 10]
    out[0, 4:, 2] = [0.5, 0.0, 0.0]  # same class as anchor 0, IoU 0.9: suppressed
    out[0, :4, 3] = [200, 160, 20, 10]
    out[0, 4:, 3] = [0.2, 0.0, 0.0]  # below conf
    det = decode(out, gain, pad, image_shape, conf=0.25, iou=0.7)
    assert det.cls.tolist() == [0, 2]
    np.testing.assert_allclose(det.conf, [0.9, 0.8])
    expected = np.array([90, 155 - 112, 110, 165 - 112]) / np.array(gain * 2)
    np.testing.assert_allclose(det.xyxy[0], expected, rtol=1e-5)
