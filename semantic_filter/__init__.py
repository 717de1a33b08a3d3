"""Texture-aware keypoint filters for any VO: the GGCM-E descriptor, its classes, and the filters.

``GgcmFilter`` computes GGCM-E around every keypoint and drops chosen classes; ``YoloFilter``
(imported lazily, it needs onnxruntime) predicts the classes with a detector. Both fit the
structural hook ``keep(image, points_xy, sizes) -> (N,) bool``; nothing here imports pyvslam.
"""

from __future__ import annotations

from typing import Any

from .direct import GgcmFilter
from .ggcm import GgcmError, extract_patches, ggcm_classes, ggcm_e, ggcm_e_at, ggcm_e_reference
from .patches import PatchSet, collect_patches

__all__ = [
    "GgcmError",
    "GgcmFilter",
    "PatchSet",
    "YoloFilter",
    "collect_patches",
    "extract_patches",
    "ggcm_classes",
    "ggcm_e",
    "ggcm_e_at",
    "ggcm_e_reference",
]


def __getattr__(name: str) -> Any:
    # YoloFilter needs onnxruntime and the YOLO module: import them only when asked for.
    if name == "YoloFilter":
        from .yolo_onnx import YoloFilter

        return YoloFilter
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
