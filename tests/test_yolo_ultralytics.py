"""The onnxruntime filter against ultralytics' own prediction of the same ONNX file, live.

Runs only where ultralytics is installed (the train venv); the recorded fixture in
``tests/test_yolo_onnx.py`` covers the base install.
"""

from __future__ import annotations

import importlib.util

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ultralytics") is None or importlib.util.find_spec("torch") is None,
    reason="ultralytics/torch not installed (the optional `train` extra; CI never has it)",
)


def test_same_boxes_as_ultralytics_predict(shared_data, tmp_path):
    from semantic_filter.yolo_train import offline_environment

    offline_environment(tmp_path)
    from ultralytics import YOLO

    from pyvslam.datasets import open_sequence
    from semantic_filter.yolo_dataset import square_tiles
    from semantic_filter.yolo_onnx import DEFAULT_MODEL, YoloFilter

    from .test_yolo_onnx import CONF, MARGIN, crop, match

    reference = YOLO(str(DEFAULT_MODEL), task="detect")
    flt = YoloFilter(conf=CONF, iou=0.7)
    compared = 0
    for name, index in (("KITTI/07", 40), ("KITTI/06", 5), ("TUM/fr2_desk_sparse", 3)):
        frame = open_sequence(name, data_root=shared_data).frame(index).image
        for tile in square_tiles(frame.shape[1], frame.shape[0]):  # the model sees tiles
            gray = np.ascontiguousarray(crop(frame, tile))
            res = reference.predict(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR),
                                    imgsz=flt.detector.info.imgsz, conf=CONF, iou=0.7,
                                    device="cpu", verbose=False)[0]
            ref_xyxy, ref_conf = res.boxes.xyxy.numpy(), res.boxes.conf.numpy()
            ref_cls = res.boxes.cls.numpy().astype(np.int64)
            det = flt.detector(gray)
            sure = ref_conf >= CONF + MARGIN
            assert (match(ref_xyxy[sure], ref_cls[sure], det.xyxy, det.cls) <= 1.0).all(), name
            ours = det.conf >= CONF + MARGIN
            assert (match(det.xyxy[ours], det.cls[ours], ref_xyxy, ref_cls) <= 1.0).all(), name
            compared += int(sure.sum())
    assert compared >= 10
