"""Configuration: frozen dataclasses whose defaults are the single source of truth.

A YAML file or ``--set key=value`` arguments only override them. An unknown key is an error
that names the key and the keys allowed at that level.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError


@dataclasses.dataclass(frozen=True)
class FeatureConfig:
    """ORB detection over a scale pyramid, spread over a grid of cells."""

    n_features: int = 2000
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 20
    min_fast_threshold: int = 7
    grid_cell_px: int = 32  # the image is split into cells this size so features spread out
    edge_threshold: int = 19
    oversample: int = 3  # ORB detects this many times the budget; the grid keeps the best spread
    fill_empty_cells: bool = False  # second, low-threshold pass in cells left without corners
    use_detection_mask: bool = False  # ask the filter where to detect, when it can say
    min_keypoints: int = 50  # fewer after the filter: the frame cannot be tracked
    # Repeated texture: a keypoint whose descriptor has a twin (fewer than twin_hamming bits
    # apart) within twin_radius_px in the same image is not used; twin_hamming 0 keeps all.
    twin_radius_px: float = 60.0
    twin_hamming: int = 20
    twin_spare: float = 0.5  # at most this share of the budget replaces repeated keypoints
    frontend_thread: bool = True  # read, detect and filter the next frames in a worker thread


@dataclasses.dataclass(frozen=True)
class InitConfig:
    """Two-view initialization."""

    min_matches: int = 100
    min_parallax_deg: float = 1.5  # 50th-largest parallax; ORB-SLAM uses 1.0 (weak pairs drift)
    min_inliers: int = 80
    min_triangulated: int = 60
    ransac_threshold_px: float = 1.0
    # The first view is kept while it matches min_matches (ORB-SLAM's rule), for at most
    # max_frames_apart frames; the second view is at least min_frames_apart frames after it
    # (the ``handheld`` preset: 5, as a 30 Hz hand-held camera moves 1.5 cm in that time).
    max_frames_apart: int = 15
    min_frames_apart: int = 1
    match_ratio: float = 0.8
    # The model of a general (non-planar) scene: "essential", the five-point essential matrix
    # (calibrated; USAC with local optimization), or "fundamental", ORB-SLAM's eight-point F.
    general_model: Literal["essential", "fundamental"] = "essential"
    essential_tries: int = 3  # USAC runs, each in its own sample order; the best score wins
    # Parallax no camera rotation explains (initializer.rotation_free_parallax); below it the
    # pair waits, whatever its triangulated points say. It keeps wrong first maps off repeated
    # texture (a third of the matches wrong), but a hand-held camera that mostly turns in front
    # of a roughly flat scene never shows 1 degree of it: the ``handheld`` preset sets 0 (off).
    min_rotation_free_parallax_deg: float = 1.0
    # ORB-SLAM's nMinGood: this share of the model's inliers must triangulate in front of both
    # views and reproject well with the chosen pose (the ``handheld`` preset: 0.9, ORB-SLAM's).
    min_good_share: float = 0.0


@dataclasses.dataclass(frozen=True)
class TrackingConfig:
    """Pose of one frame against the map."""

    search_radius_px: float = 15.0
    max_hamming: int = 64
    ratio: float = 0.9
    min_inliers: int = 30
    pnp_reprojection_px: float = 3.0
    refine_radius_px: float = 5.0  # second search, around the refined pose
    refine_rounds: int = 4  # motion-only BA: inlier/outlier reclassifications
    refine_iterations: int = 10  # Gauss-Newton steps per round (most converge in 3-5)
    lost_frames_before_reinit: int = 5  # relocalization attempts before starting a new map
    relocalize_keyframes: int = 5
    # When the motion model's search finds fewer than 2 * min_inliers points, match the frame
    # against the frame before, fit the rotation between the two (a homography RANSAC with
    # rotation_ransac_px, then the best rotation of the inliers' rays) and search again from
    # it: a hand-held camera changes its turn rate faster than a motion model follows (the
    # ``handheld`` preset turns it on; a car's frames are not related by a rotation).
    rotation_prediction: bool = False
    rotation_ransac_px: float = 4.0


@dataclasses.dataclass(frozen=True)
class MappingConfig:
    """Keyframe selection, triangulation and culling."""

    keyframe_min_frames: int = 1
    keyframe_max_frames: int = 10
    keyframe_tracked_ratio: float = 0.8
    keyframe_min_inliers: int = (
        80  # fewer tracked points: a keyframe now (60 lost KITTI 06, 3/11 seeds)
    )
    keyframe_ref_min_obs: int = 3  # reference keyframe points count when seen this often
    min_triangulation_angle_deg: float = 1.0
    max_reprojection_px: float = 2.5
    local_keyframes: int = 10  # their points are the local map searched in each frame
    triangulation_neighbours: int = 4  # partners 1, 2, 4, 8 keyframes back make new points
    triangulation_ratio: float = 0.8
    triangulation_hamming: int = 50
    cull_found_ratio: float = 0.25  # a new point found in fewer of the frames that see it dies
    keep_keyframes: int = 20  # keyframes with full data; older ones keep only their pose


@dataclasses.dataclass(frozen=True)
class BackendConfig:
    """Local bundle adjustment over the newest keyframe and its covisible neighbours."""

    window_size: int = 8  # at most this many keyframes optimized: the newest and its covisible
    min_covisible: int = 15  # shared points that make a keyframe covisible (ORB-SLAM's 15)
    fixed_keyframes: int = 2  # held fixed at least (the gauge and the monocular scale)
    huber_px: float = 2.0
    iterations: int = 5  # LM converges in fewer on KITTI 07 (same ATE at 5 and 10)
    pixel_sigma: float = 1.0
    gate_px: float = 8.0
    enabled: bool = True
    every_keyframes: int = 1  # optimize at every n-th keyframe (2: half the BA time)
    # Optimize in a helper process while the front end runs in its own thread (gtsam holds the
    # GIL while it optimizes, which would stop that thread); the same result either way.
    helper_process: bool = True
    helper_timeout_s: float = 120.0  # a window not back by then: the helper is hung (an error)
    # A keyframe's window may be optimized while the frames of the next deferred_s seconds (of
    # the sequence's own time) are tracked: it is written into the map before the first frame
    # that much later, or at the next keyframe if that comes first. As ORB-SLAM's local mapping
    # thread, but always at that same point, so runs stay repeatable bit for bit. 0: the window
    # is optimized before the next frame is tracked.
    deferred_s: float = 0.3


@dataclasses.dataclass(frozen=True)
class VOConfig:
    """Everything the odometry reads."""

    features: FeatureConfig = dataclasses.field(default_factory=FeatureConfig)
    init: InitConfig = dataclasses.field(default_factory=InitConfig)
    tracking: TrackingConfig = dataclasses.field(default_factory=TrackingConfig)
    mapping: MappingConfig = dataclasses.field(default_factory=MappingConfig)
    backend: BackendConfig = dataclasses.field(default_factory=BackendConfig)


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict of a config dataclass (for ``run.json``)."""
    return dataclasses.asdict(cfg)


def _coerce(value: Any, target: type, key: str) -> Any:
    if typing.get_origin(target) is Literal:
        allowed = typing.get_args(target)
        if value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            raise ConfigError(f"config key {key!r} expects one of {choices}, got {value!r}")
        return value
    if isinstance(value, str) and target is not str:
        try:
            if target is bool:
                low = value.strip().lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            value = target(value)
        except ValueError:
            raise ConfigError(
                f"config key {key!r} expects {target.__name__}, got {value!r}"
            ) from None
    if target is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if target in (int, float, bool, str) and not isinstance(value, target):
        raise ConfigError(f"config key {key!r} expects {target.__name__}, got {value!r}")
    if target is int and isinstance(value, bool):
        raise ConfigError(f"config key {key!r} expects int, got {value!r}")
    if isinstance(value, float) and math.isnan(value):  # NaN passes no comparison: never valid
        raise ConfigError(f"config key {key!r} expects a number, got NaN")
    return value


def override(cfg: Any, changes: dict[str, Any], prefix: str = "") -> Any:
    """A copy of dataclass ``cfg`` with nested ``changes`` applied.

    Args:
        cfg: a config dataclass instance.
        changes: nested dict (``{"features": {"n_features": 1000}}``) or dotted keys
            (``{"features.n_features": 1000}``).
    Raises:
        ConfigError: for an unknown key or a value of the wrong type.
    """
    nested: dict[str, Any] = {}
    for key, value in changes.items():
        head, _, rest = str(key).partition(".")
        if rest:
            nested.setdefault(head, {})
            if not isinstance(nested[head], dict):
                raise ConfigError(
                    f"config key {prefix + head!r} is set both as a value and a section"
                )
            nested[head][rest] = value
        else:
            if isinstance(value, dict) and isinstance(nested.get(head), dict):
                nested[head].update(value)
            else:
                nested[head] = value
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    hints = typing.get_type_hints(type(cfg))
    updates: dict[str, Any] = {}
    for key, value in nested.items():
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            raise ConfigError(f"unknown config key {prefix + key!r}; allowed: {allowed}")
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"config key {prefix + key!r} is a section; give its keys")
            updates[key] = override(current, value, prefix + key + ".")
        else:
            updates[key] = _coerce(value, hints[key], prefix + key)
    return dataclasses.replace(cfg, **updates)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML config file into a dict (an empty file gives {})."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p} not found")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {p} is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of keys, got {type(data).__name__}")
    return data


def parse_key_values(items: list[str] | None, what: str = "argument") -> dict[str, str]:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}``; a malformed item is a ConfigError."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"{what} {item!r} must look like key=value")
        out[key] = value.strip()
    return out
