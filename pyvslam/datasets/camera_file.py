"""Camera files in the ORB-SLAM3 settings format, so users can reuse the ones they already have.

A file looks like::

    %YAML:1.0
    Camera.fx: 707.0912      # or Camera1.fx (ORB-SLAM3 >= 1.0)
    Camera.fy: 707.0912
    Camera.cx: 601.8873
    Camera.cy: 183.1104
    Camera.k1: 0.0           # k1 k2 p1 p2 required, k3 optional
    Camera.k2: 0.0
    Camera.p1: 0.0
    Camera.p2: 0.0
    Camera.width: 1226
    Camera.height: 370
    Camera.fps: 10           # optional
    Camera.readout_s: 0.0    # optional: a rolling shutter's readout time, seconds (not ORB-SLAM3's)

The OpenCV ``%YAML:1.0`` header is not YAML 1.1, so it is blanked before parsing (keeping line
numbers), and the file is read as a node tree so every message can name ``file:line``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from ..camera import Camera
from ..errors import CameraError, not_found

REQUIRED = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "width", "height")
OPTIONAL = ("k3", "fps", "readout_s")
PREFIXES = ("Camera.", "Camera1.")
# ORB-SLAM3's Camera.type values this pinhole model reads ("Rectified": a rectified stereo
# pair's left camera, pinhole without distortion); KannalaBrandt8 (fisheye) is not one.
SUPPORTED_TYPES = ("PinHole", "Rectified")


@dataclass(frozen=True)
class CameraSettings:
    """What a camera file holds: the camera and, when given, the frame rate (frames/s)."""

    camera: Camera
    fps: float | None


def read_camera_file(path: str | Path) -> Camera:
    """The :class:`Camera` of an ORB-SLAM3 settings file.

    Raises:
        CameraError: the file is missing or unreadable, a field is missing or not a finite
            number, or the focal length or image size is not positive.
    """
    return read_camera_settings(path).camera


def read_camera_settings(path: str | Path) -> CameraSettings:
    """The camera and optional ``Camera.fps`` of an ORB-SLAM3 settings file (see module doc)."""
    path = Path(path)
    values = _read_fields(path)
    for key in ("fx", "fy"):
        if values[key][0] <= 0:
            raise CameraError(
                f"{path}:{values[key][1]}: focal length {key} must be positive, "
                f"got {values[key][0]}"
            )
    for key in ("width", "height"):
        value, line = values[key]
        if value <= 0 or value != int(value):
            raise CameraError(f"{path}:{line}: image {key} must be a positive integer, got {value}")
    if "fps" in values and values["fps"][0] <= 0:
        raise CameraError(
            f"{path}:{values['fps'][1]}: fps must be positive, got {values['fps'][0]}"
        )
    k3 = values.get("k3", (0.0, None))[0]
    try:
        camera = Camera(
            width=int(values["width"][0]),
            height=int(values["height"][0]),
            fx=values["fx"][0],
            fy=values["fy"][0],
            cx=values["cx"][0],
            cy=values["cy"][0],
            dist=(values["k1"][0], values["k2"][0], values["p1"][0], values["p2"][0], k3),
            readout_s=values.get("readout_s", (0.0, None))[0],
        )
    except CameraError as exc:  # an implausible value: say which file holds it
        raise CameraError(f"{path}: {exc}") from None
    fps = values["fps"][0] if "fps" in values else None
    return CameraSettings(camera=camera, fps=fps)


def _read_fields(path: Path) -> dict[str, tuple[float, int]]:
    """{field: (value, line)} for the required and optional fields found in the file."""
    nodes = _top_level_nodes(path)
    _check_model(path, nodes)
    values: dict[str, tuple[float, int]] = {}
    for field in REQUIRED + OPTIONAL:
        key = next((p + field for p in PREFIXES if p + field in nodes), None)
        if key is None:
            if field in REQUIRED:
                raise CameraError(
                    f"{path}: missing field Camera.{field} (or Camera1.{field}); a camera file "
                    f"needs {', '.join('Camera.' + f for f in REQUIRED)}"
                )
            continue
        node = nodes[key]
        line = node.start_mark.line + 1
        text = node.value if isinstance(node, yaml.ScalarNode) else None
        try:
            # YAML spells NaN and infinity ".nan" / ".inf", which float() does not read.
            raw = str(text).strip().strip("\"'").lower()
            value = float(raw.replace(".nan", "nan").replace(".inf", "inf"))
        except ValueError:
            raise CameraError(f"{path}:{line}: {key} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise CameraError(f"{path}:{line}: {key} must be finite, got {text!r}")
        values[field] = (value, line)
    return values


def _check_model(path: Path, nodes: dict[str, yaml.Node]) -> None:
    """Refuse a ``Camera.type`` this pinhole model would silently misread (KannalaBrandt8)."""
    for key in (p + "type" for p in PREFIXES):
        node = nodes.get(key)
        if node is None:
            continue
        kind = str(node.value).strip().strip("\"'") if isinstance(node, yaml.ScalarNode) else node
        if kind not in SUPPORTED_TYPES:
            raise CameraError(
                f"{path}:{node.start_mark.line + 1}: {key} {kind!r} is not supported; "
                f"expected {' or '.join(SUPPORTED_TYPES)} (radial-tangential distortion)"
            )


def _top_level_nodes(path: Path) -> dict[str, yaml.Node]:
    """The top-level mapping of a settings file as {key: value node}, header blanked."""
    if not path.is_file():
        raise CameraError(not_found(path, "camera file"))
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if lines and lines[0].startswith("%YAML"):
        lines[0] = ""  # OpenCV's "%YAML:1.0" is not a directive PyYAML accepts
    try:
        root = yaml.compose("\n".join(lines))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else f"{path}"
        raise CameraError(
            f"{where}: not a YAML settings file ({getattr(exc, 'problem', exc)})"
        ) from None
    if not isinstance(root, yaml.MappingNode):
        raise CameraError(f"{path}: expected 'Camera.fx: value' lines, found no mapping")
    nodes: dict[str, yaml.Node] = {}
    for key, value in root.value:
        if not isinstance(key, yaml.ScalarNode):
            continue
        if key.value in nodes:  # YAML keeps the last silently; which one was meant?
            first = nodes[key.value].start_mark.line + 1
            raise CameraError(
                f"{path}:{key.start_mark.line + 1}: {key.value} is given twice (first on line "
                f"{first}); keep one"
            )
        nodes[key.value] = value
    return nodes
