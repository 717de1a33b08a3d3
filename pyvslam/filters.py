"""The keypoint-filter hook: a structural protocol, a registry by name, and mask validation.

A filter is any object with a ``name`` and a ``keep`` method; it needs nothing from pyvslam
(``semantic_filter`` implements it without importing this module). The odometry calls it on
every frame after detection and before matching, and validates what it returns.
"""

from __future__ import annotations

import importlib
import json
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import FilterError, interrupt_in_chain


@runtime_checkable
class KeypointFilter(Protocol):
    """What the odometry needs of a filter.

    ``keep(image, points_xy, sizes)``: image (H, W) uint8 gray; points_xy (N, 2) float32 pixels;
    sizes (N,) float32 pixels. Returns (N,) bool, True = keep. Must not modify its inputs.

    Optional ``detection_mask(image) -> (H, W) uint8`` (0 = do not detect here): when a filter
    has it and the config asks for it, the feature budget is spent outside the dropped regions.

    Optional ``on_frame(index, timestamp)``: called first for every frame, in frame order, for
    a filter that must know which frame it sees (``synth_mask`` reads that frame's mask).
    """

    name: str

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray: ...


class KeepAll:
    """A filter that keeps every keypoint (a run with it equals a run with no filter)."""

    name = "keep_all"

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        return np.ones(len(points_xy), dtype=bool)


def _import_class(spec: str) -> Any:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # ImportError, or the module's own SyntaxError/error at import
        raise FilterError(
            f"filter {spec!r}: cannot import module {module_name!r} ({type(exc).__name__}: {exc})"
        ) from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise FilterError(f"filter {spec!r}: module {module_name!r} has no {attr!r}") from None


_BUILTIN = {
    "ggcm": "semantic_filter:GgcmFilter",
    "yolo": "semantic_filter:YoloFilter",
    "keep_all": "pyvslam.filters:KeepAll",
    "synth_mask": "pyvslam.datasets.synth.mask_filter:SynthMaskFilter",
}


def make_filter(spec: str | None, args: dict[str, str] | None = None) -> KeypointFilter | None:
    """Build a filter from its name (``none``, ``ggcm``, ``yolo``) or ``module:Class``.

    Args:
        spec: the filter's name or import path; ``None`` or ``"none"`` means no filter.
        args: ``key=value`` strings from the command line. A class with a ``from_args``
            classmethod parses them itself; any other class gets them as keyword arguments.
    """
    args = dict(args or {})
    if spec is None or spec == "none":
        if args:
            raise FilterError(f"filter 'none' takes no arguments, got {sorted(args)}")
        return None
    target = _BUILTIN.get(spec, spec)
    if ":" not in target:
        raise FilterError(
            f"unknown filter {spec!r}; use none, {', '.join(k for k in _BUILTIN if k != 'keep_all')}"
            " or module:Class"
        )
    cls = _import_class(target)
    try:
        flt = cls.from_args(args) if hasattr(cls, "from_args") else cls(**args)
    except FilterError:
        raise
    except Exception as exc:  # the filter's own code refused its arguments, in its own words
        raise FilterError(f"filter {spec!r}: bad arguments {args}: {exc}") from None
    if not isinstance(flt, KeypointFilter):
        raise FilterError(f"filter {spec!r} has no name attribute or keep() method")
    return flt


def call_filter(flt: KeypointFilter, method: str, *args: Any) -> Any:
    """``flt.<method>(*args)``; whatever it raises becomes a FilterError naming the filter.

    A filter is the user's code: its own error must still reach the command line as one line
    saying which filter and which call failed (the original stays chained as the cause).
    """
    try:
        return getattr(flt, method)(*args)
    except FilterError:
        raise
    except Exception as exc:
        if interrupt_in_chain(exc) is not None:  # Ctrl-C inside compiled code: not the filter's
            raise
        name = getattr(flt, "name", type(flt).__name__)
        why = f"{type(exc).__name__}: {exc}"
        raise FilterError(f"filter {name!r}: {method}() raised {why}") from exc


def validate_stats(flt: KeypointFilter, stats: Any) -> dict | None:
    """Check a filter's ``stats()``: None or a dict that ``run.json`` can hold, else FilterError."""
    name = getattr(flt, "name", type(flt).__name__)
    if stats is None:
        return None
    if not isinstance(stats, dict):
        got = type(stats).__name__
        raise FilterError(f"filter {name!r} stats() returned {got}; expected a dict")
    from .io import to_jsonable

    for key, value in stats.items():
        try:
            json.dumps(to_jsonable({key: value}), allow_nan=False)
        except (TypeError, ValueError):
            raise FilterError(
                f"filter {name!r} stats() returned {key!r}: {type(value).__name__}, which "
                "run.json cannot hold; return numbers, strings, lists or dicts of them"
            ) from None
    return stats


def validate_keep_mask(flt: KeypointFilter, mask: Any, n: int) -> np.ndarray:
    """Check a filter's keep-mask: an (n,) bool array, else a FilterError naming the filter."""
    name = getattr(flt, "name", type(flt).__name__)
    arr = np.asarray(mask) if mask is not None else None
    if arr is None or arr.dtype != np.bool_ or arr.shape != (n,):
        got = "None" if arr is None else f"{arr.dtype} array of shape {arr.shape}"
        raise FilterError(f"filter {name!r} returned {got}; expected a bool array of shape ({n},)")
    return arr


def validate_detection_mask(flt: KeypointFilter, mask: Any, shape: tuple[int, int]) -> np.ndarray:
    """Check a filter's detection mask: (H, W) uint8, else a FilterError naming the filter."""
    name = getattr(flt, "name", type(flt).__name__)
    arr = np.asarray(mask) if mask is not None else None
    if arr is None or arr.dtype != np.uint8 or arr.shape != tuple(shape):
        got = "None" if arr is None else f"{arr.dtype} array of shape {arr.shape}"
        raise FilterError(
            f"filter {name!r} detection_mask returned {got}; expected uint8 of shape {tuple(shape)}"
        )
    return arr
