"""Synthetic monocular sequences with exact ground truth, written in the TUM layout.

``render(out, preset)`` ray-casts a textured scene along a known path and writes::

    out/rgb/<timestamp>.png      (H, W) uint8 grey frames
    out/mask/<timestamp>.png     255 where the pixel shows dense/repetitive texture, else 0
    out/rgb.txt, out/groundtruth.txt (TUM: t tx ty tz qx qy qz qw, T_world_cam, metres)
    out/camera.yaml              ORB-SLAM3 settings (pinhole; fr1's distortion for hand-held)
    out/synth.json               what was rendered (preset, seed, size); marks the folder

The same arguments give byte-identical files. Presets: see :data:`PRESETS`; the hand-held ones
add motion blur, a rolling shutter, auto-exposure, noise and lens distortion (:mod:`.imaging`).
"""

from .imaging import EFFECTS, HANDHELD, PLAIN, Imaging, parse_effects, with_effects
from .presets import DEFAULT_FRAMES, PRESETS, get_preset
from .writer import camera_for, render, scene_for, trajectory_for

__all__ = [
    "DEFAULT_FRAMES",
    "EFFECTS",
    "HANDHELD",
    "PLAIN",
    "PRESETS",
    "Imaging",
    "camera_for",
    "get_preset",
    "parse_effects",
    "render",
    "scene_for",
    "trajectory_for",
    "with_effects",
]
