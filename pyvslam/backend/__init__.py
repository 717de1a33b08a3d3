"""The backend: local bundle adjustment in GTSAM, behind numpy types."""

from .bundle_adjustment import BAProblem, BAResult, bundle_adjust

__all__ = ["BAProblem", "BAResult", "bundle_adjust"]
