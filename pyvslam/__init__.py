"""pyvslam: a pure-Python monocular ORB visual odometry with a semantic keypoint-filter hook."""

import os

# onnxruntime phones home unless told not to, and must be told before it is first imported.
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")

__version__ = "0.1.0"

from .errors import PyVslamError


def run(*args, **kwargs):
    """Run the odometry on a sequence; see :func:`pyvslam.api.run`."""
    from .api import run as _run

    return _run(*args, **kwargs)


__all__ = ["PyVslamError", "__version__", "run"]
