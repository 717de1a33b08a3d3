"""The backend: local bundle adjustment in GTSAM (behind numpy types) and window selection.

``from pyvslam.backend.bundle_adjustment import BAProblem, BAResult, bundle_adjust``; the
package itself imports nothing, so that gtsam is loaded only when bundle adjustment runs.
"""
