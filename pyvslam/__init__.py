"""pyvslam: a pure-Python monocular ORB visual odometry with a semantic keypoint-filter hook."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

# onnxruntime phones home unless told not to, and must be told before it is first imported.
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")

__version__ = "0.1.0"

from .errors import PyVslamError

if TYPE_CHECKING:
    from .api import run

__all__ = ["PyVslamError", "__version__", "run"]


def __getattr__(name: str) -> Any:
    # ``pyvslam.run`` is :func:`pyvslam.api.run` itself (its signature and docstring for help()),
    # imported on first use: ``import pyvslam`` alone (the CLI's start, the BA helper process)
    # stays free of OpenCV and numpy.
    if name == "run":
        from .api import run

        return run
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
