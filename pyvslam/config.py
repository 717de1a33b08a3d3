"""Configuration: frozen dataclasses whose defaults are the single source of truth.

A YAML file or ``--set key=value`` arguments only override them. An unknown key is an error
that names the key and the keys allowed at that level.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError, not_found


@dataclasses.dataclass(frozen=True)
class Range:
    """The values a numeric config key accepts: ``lo``..``hi``, each end closed unless open."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def holds(self, value: float) -> bool:
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return bool(above and below)

    def __str__(self) -> str:
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"{left}{self.lo:g}, {self.hi:g}{right}"


def num(default: float, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False):
    """A numeric dataclass field whose allowed range lives next to its default (``metadata``)."""
    return dataclasses.field(default=default, metadata={"range": Range(lo, hi, lo_open, hi_open)})


# Common ranges. Upper ends are far beyond any useful value; they exist so that a typo
# (an extra zero, ``inf``) is an error rather than a run that silently does nothing.
COUNT = 100_000
PIXELS = 10_000.0
BITS = 256  # an ORB descriptor has 256 bits


@dataclasses.dataclass(frozen=True)
class FeatureConfig:
    """ORB detection over a scale pyramid, spread over a grid of cells."""

    n_features: int = num(2000, 1, COUNT)
    scale_factor: float = num(1.2, 1.0, 2.0, lo_open=True)  # 1 would make every level alike
    n_levels: int = num(8, 1, 16)  # 1.2 ** 15: a 15x smaller image is the smallest useful level
    fast_threshold: int = num(20, 1, 254)  # a gray-level difference (uint8 images)
    min_fast_threshold: int = num(7, 1, 254)
    # the image is split into cells this size so features spread out
    grid_cell_px: int = num(32, 4, 4096)
    # ORB's border, pixels: it must leave the image (and its levels) room to detect in
    edge_threshold: int = num(19, 1, 100)
    # ORB detects this many times the budget; the grid keeps the best spread
    oversample: int = num(3, 1, 20)
    fill_empty_cells: bool = False  # second, low-threshold pass in cells left without corners
    use_detection_mask: bool = False  # ask the filter where to detect, when it can say
    min_keypoints: int = num(50, 1, COUNT)  # fewer after the filter: the frame cannot be tracked
    # Repeated texture: a keypoint whose descriptor has a twin (fewer than twin_hamming bits
    # apart) within twin_radius_px in the same image is not used; twin_hamming 0 keeps all.
    twin_radius_px: float = num(60.0, 0.0, PIXELS, lo_open=True)
    twin_hamming: int = num(20, 0, BITS)
    # at most this share of the budget replaces repeated keypoints
    twin_spare: float = num(0.5, 0.0, 1.0)
    frontend_thread: bool = True  # read, detect and filter the next frames in a worker thread


@dataclasses.dataclass(frozen=True)
class InitConfig:
    """Two-view initialization."""

    min_matches: int = num(100, 8, COUNT)  # eight: the fewest any two-view model is fitted to
    # 50th-largest parallax; ORB-SLAM uses 1.0 (weak pairs drift)
    min_parallax_deg: float = num(1.5, 0.0, 90.0, hi_open=True)
    min_inliers: int = num(80, 8, COUNT)
    min_triangulated: int = num(60, 1, COUNT)
    ransac_threshold_px: float = num(1.0, 0.0, 100.0, lo_open=True)
    # The first view is kept while it matches min_matches (ORB-SLAM's rule), for at most
    # max_frames_apart frames; the second view is at least min_frames_apart frames after it
    # (the ``handheld`` preset: 5, as a 30 Hz hand-held camera moves 1.5 cm in that time).
    max_frames_apart: int = num(15, 1, COUNT)
    min_frames_apart: int = num(1, 1, COUNT)
    # The run's first map only: while its first view still shares patient_matches matches with
    # the frame, no pair closer than patient_frames_apart frames is tried (0: off). A camera
    # that has hardly left its first view loses nothing by waiting, and the first map's depths
    # are what later frames measure their own translation against: at a short baseline their
    # noise makes the tracking read a sideways step as a turn (rotation_handheld with the
    # ``handheld`` preset and 15: 1.08 % of the path against 1.61 %). Not in that preset: the
    # walks of room_handheld and loop_room (0.33 m/s) have their parallax by frame 5, and
    # waiting cost loop_room its loops (benchmarks/RESULTS.md). A map started after a loss
    # starts as soon as it can (waiting there too cost fr1_rpy more new maps).
    patient_frames_apart: int = num(0, 0, COUNT)
    patient_matches: int = num(400, 8, COUNT)
    match_ratio: float = num(0.8, 0.0, 1.0, lo_open=True)
    # The model of a general (non-planar) scene: "essential", the five-point essential matrix
    # (calibrated; USAC with local optimization), or "fundamental", ORB-SLAM's eight-point F.
    general_model: Literal["essential", "fundamental"] = "essential"
    # USAC runs, each in its own sample order; the best score wins
    essential_tries: int = num(3, 1, 100)
    # Parallax no camera rotation explains (initializer.rotation_free_parallax); below it the
    # pair waits, whatever its triangulated points say. It keeps wrong first maps off repeated
    # texture (a third of the matches wrong), but a hand-held camera that mostly turns in front
    # of a roughly flat scene never shows 1 degree of it: the ``handheld`` preset sets 0 (off).
    min_rotation_free_parallax_deg: float = num(1.0, 0.0, 90.0, hi_open=True)
    # ORB-SLAM's nMinGood: this share of the model's inliers must triangulate in front of both
    # views and reproject well with the chosen pose (the ``handheld`` preset: 0.9, ORB-SLAM's).
    min_good_share: float = num(0.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class TrackingConfig:
    """Pose of one frame against the map."""

    search_radius_px: float = num(15.0, 0.0, PIXELS, lo_open=True)
    max_hamming: int = num(64, 0, BITS)
    ratio: float = num(0.9, 0.0, 1.0, lo_open=True)
    min_inliers: int = num(30, 4, COUNT)  # four: the fewest points PnP solves from
    pnp_reprojection_px: float = num(3.0, 0.0, 100.0, lo_open=True)
    # second search, around the refined pose
    refine_radius_px: float = num(5.0, 0.0, PIXELS, lo_open=True)
    # motion-only BA: inlier/outlier reclassifications
    refine_rounds: int = num(4, 1, 100)
    # Gauss-Newton steps per round (most converge in 3-5)
    refine_iterations: int = num(10, 1, 1000)
    # after frames without a pose: the tight search and refinement again from each refined
    # pose while that finds more inliers, this many times at most (0: once, as for any frame)
    after_loss_passes: int = num(3, 0, 100)
    # frames tried and not posed before a new map is started (a frame too dark or blank to
    # give keypoints is no try: a blackout does not use them up)
    lost_frames_before_reinit: int = num(5, 0, COUNT)
    relocalize_keyframes: int = num(5, 1, 1000)
    # When the motion model's search finds fewer than 2 * min_inliers points, match the frame
    # against the frame before, fit the rotation between the two (a homography RANSAC with
    # rotation_ransac_px, then the best rotation of the inliers' rays) and search again from
    # it: a hand-held camera changes its turn rate faster than a motion model follows (the
    # ``handheld`` preset turns it on; a car's frames are not related by a rotation).
    rotation_prediction: bool = False
    rotation_ransac_px: float = num(4.0, 0.0, 100.0, lo_open=True)
    # A frame the map cannot pose, whose keypoints the frame before explains as a turn of the
    # camera (at least bridge_min_matches homography inliers), is posed by that turn about the
    # previous centre: the map is out of view while the camera turns, the frame matches the one
    # before (TrackState.BRIDGED). At most bridge_frames in a row (0: never), and no keyframe
    # is made of them; the search for the map goes on from each.
    bridge_frames: int = num(0, 0, COUNT)
    bridge_min_matches: int = num(100, 4, COUNT)
    # A rolling shutter undone (pyvslam.frontend.shutter): each keypoint turned back by the
    # camera's turn since the frame before over its row's share of the readout. Seconds from
    # the first row's exposure to the last one's; negative: the camera's own (Camera.readout_s,
    # 0 for a global shutter); 0: not undone.
    readout_s: float = num(-1.0, -1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class MappingConfig:
    """Keyframe selection, triangulation and culling."""

    keyframe_min_frames: int = num(1, 0, COUNT)
    keyframe_max_frames: int = num(10, 1, COUNT)
    # frames after a frame found again (after a loss, or at an old place) before the next
    # keyframe (ORB-SLAM waits a second's frames): they track against the map that knew the
    # place, not against a keyframe made from the first, uncertain pose
    relocalized_pause_frames: int = num(30, 0, COUNT)
    keyframe_tracked_ratio: float = num(0.8, 0.0, 1.0, lo_open=True)
    # fewer tracked points: a keyframe now (60 lost KITTI 06, 3/11 seeds)
    keyframe_min_inliers: int = num(80, 0, COUNT)
    # reference keyframe points count when seen this often
    keyframe_ref_min_obs: int = num(3, 1, 1000)
    min_triangulation_angle_deg: float = num(1.0, 0.0, 90.0, hi_open=True)
    # a partner this close (its baseline over the partner's median scene depth) makes no points
    # (ORB-SLAM's 0.01; 0: any baseline): what the parallax threshold picks out of such a pair
    # is noise, points placed too near, and a turning camera's map shrinks with them
    min_baseline_depth_ratio: float = num(0.0, 0.0, 1.0)
    # their points are the local map searched in each frame
    local_keyframes: int = num(10, 1, 1000)
    # partners 1, 2, 4, 8 keyframes back make new points
    triangulation_neighbours: int = num(4, 1, 16)
    triangulation_ratio: float = num(0.8, 0.0, 1.0, lo_open=True)
    triangulation_hamming: int = num(50, 0, BITS)
    # a new point found in fewer of the frames that see it dies
    cull_found_ratio: float = num(0.25, 0.0, 1.0)
    # keyframes with full data; older ones keep only their pose
    keep_keyframes: int = num(20, 2, COUNT)
    # ORB-SLAM's keyframe culling: a keyframe of which at least this share of points is also
    # seen by cull_keyframe_observers other keyframes, each at the same or a finer scale (one
    # pyramid level coarser at most), is redundant and gives up its observations (ORB-SLAM's
    # 0.9; 0: never). Its pose stays; its frames follow the next keyframe.
    cull_keyframe_share: float = num(0.0, 0.0, 1.0)
    cull_keyframe_observers: int = num(3, 1, COUNT)


@dataclasses.dataclass(frozen=True)
class BackendConfig:
    """Local bundle adjustment over the newest keyframe and its covisible neighbours."""

    # "recent": the last window_size keyframes, the oldest fixed; "covisibility": the newest
    # keyframe and its covisible ones, every other observer of their points fixed (ORB-SLAM's
    # way; on the KITTI clips, 11 seeds: 0.310 m and 0.142 m median against 0.279 and 0.101)
    window: Literal["covisibility", "recent"] = "recent"
    # at most this many keyframes optimized (the newest and its covisible); two at least: one
    # fixed (the gauge), one to optimize
    window_size: int = num(8, 2, 1000)
    min_covisible: int = num(15, 1, COUNT)  # shared points that make keyframes covisible
    # held fixed at least (the gauge and the monocular scale); fewer than window_size
    fixed_keyframes: int = num(2, 1, 999)
    huber_px: float = num(2.0, 0.0, 100.0, lo_open=True)
    # LM converges in fewer on KITTI 07 (same ATE at 5 and 10)
    iterations: int = num(5, 1, 1000)
    pixel_sigma: float = num(1.0, 0.0, 100.0, lo_open=True)
    gate_px: float = num(8.0, 0.0, PIXELS, lo_open=True)
    enabled: bool = True
    # optimize at every n-th keyframe (2: half the BA time)
    every_keyframes: int = num(1, 1, 1000)
    # Optimize in a helper process while the front end runs in its own thread (gtsam holds the
    # GIL while it optimizes, which would stop that thread); the same result either way.
    helper_process: bool = True
    # a window not back from the helper by then: it is hung (a BackendError)
    helper_timeout_s: float = num(120.0, 0.0, 86400.0, lo_open=True)
    # A keyframe's window may be optimized while the frames of the next deferred_s seconds (of
    # the sequence's own time) are tracked: it is written into the map before the first frame
    # that much later, or at the next keyframe if that comes first. As ORB-SLAM's local mapping
    # thread, but always at that same point, so runs stay repeatable bit for bit. 0: the window
    # is optimized before the next frame is tracked.
    deferred_s: float = num(0.3, 0.0, 3600.0)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Place recognition at each keyframe: loops closed and maps merged (ORB-SLAM3's)."""

    enabled: bool = True
    # a place seen by an earlier map (after a reinitialization) joins the two maps
    merge: bool = True
    # a loop's keyframes this many apart at least; as many keyframes between two loops
    min_keyframes_apart: int = num(20, 1, COUNT)
    # consecutive keyframes that must see the place before it is accepted (ORB-SLAM: 3)
    consistency: int = num(2, 0, 100)
    max_hamming: int = num(50, 0, BITS)
    ratio: float = num(0.75, 0.0, 1.0, lo_open=True)
    # landmark matches the Sim(3) must explain
    min_inliers: int = num(20, 3, COUNT)
    # points of the recognized keyframe's group the new keyframe must be tracked against
    min_matches: int = num(40, 1, COUNT)
    # the loop's scale from the tracked points' depths and the RANSAC Sim(3)'s scale may differ
    # by this factor at most (a map whose scale has collapsed gives depths near zero)
    max_scale_disagreement: float = num(2.0, 1.0, 1e6, lo_open=True)
    # a loop that turns the new keyframe by more than this is refused: the odometry's own
    # rotation drift between two visits stays a few degrees (3.8 after the 16 m of
    # room_handheld), while a place taken for another that looks the same (the same poster on
    # two walls) turns it by tens (20.6 there). Not for merges: a new map has its own axes.
    max_turn_deg: float = num(10.0, 0.0, 180.0, lo_open=True)
    # successive keyframes that must find the same loop again, their corrections agreeing
    # with the first one's (ORB-SLAM3 checks a place in the keyframes after it): a loop
    # measured from few points once is not applied; 0: the first measurement is applied
    confirmations: int = num(1, 0, 10)
    # Levenberg-Marquardt iterations of the global bundle adjustment after a loop's pose
    # graph (every keyframe, every point); 0: none
    global_ba_iterations: int = num(10, 0, 1000)
    # the global bundle adjustment is written this many frames after its loop (optimized
    # meanwhile in a helper process, the tracking going on: frames, since what the helper
    # overlaps is the tracking's own time per frame); 0: at once, in-process
    global_ba_delay_frames: int = num(30, 0, COUNT)


@dataclasses.dataclass(frozen=True)
class RelocalizationConfig:
    """A lost frame is posed against the keyframes of the map it resembles (bag of words)."""

    enabled: bool = True
    # keyframe groups tried per lost frame, best first
    candidates: int = num(3, 1, 100)


@dataclasses.dataclass(frozen=True)
class VOConfig:
    """Everything the odometry reads."""

    features: FeatureConfig = dataclasses.field(default_factory=FeatureConfig)
    init: InitConfig = dataclasses.field(default_factory=InitConfig)
    tracking: TrackingConfig = dataclasses.field(default_factory=TrackingConfig)
    mapping: MappingConfig = dataclasses.field(default_factory=MappingConfig)
    backend: BackendConfig = dataclasses.field(default_factory=BackendConfig)
    loop: LoopConfig = dataclasses.field(default_factory=LoopConfig)
    relocalization: RelocalizationConfig = dataclasses.field(default_factory=RelocalizationConfig)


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


def _check_range(field: dataclasses.Field, value: Any, key: str) -> None:
    rng = field.metadata.get("range")
    if rng is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not rng.holds(value):
        raise ConfigError(f"config key {key!r} must be in {rng}, got {value!r}")


# Keys whose values limit each other: (smaller key, larger key, strictly smaller).
ORDERED = (
    ("features.min_fast_threshold", "features.fast_threshold", False),
    ("features.min_keypoints", "features.n_features", False),
    ("mapping.keyframe_min_frames", "mapping.keyframe_max_frames", False),
    ("backend.fixed_keyframes", "backend.window_size", True),
    ("backend.window_size", "mapping.keep_keyframes", False),  # older keyframes lose their data
)


def _get(cfg: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


def check_config(cfg: Any, prefix: str = "") -> None:
    """Every numeric key of a config tree within its range, and the ordered pairs in order.

    :func:`override` checks each key it sets; this checks a tree built any other way (a
    ``VOConfig(...)`` made in Python) and the keys that limit each other.

    Raises:
        ConfigError: naming the key, its value and the range expected.
    """
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            check_config(value, prefix + f.name + ".")
        else:
            _check_range(f, value, prefix + f.name)
    if prefix or not isinstance(cfg, VOConfig):
        return
    for small, large, strict in ORDERED:
        a, b = _get(cfg, small), _get(cfg, large)
        if a > b or (strict and a == b):
            relation = "smaller than" if strict else "at most"
            raise ConfigError(f"config key {small!r} ({a}) must be {relation} {large!r} ({b})")


def override(cfg: Any, changes: dict[str, Any], prefix: str = "") -> Any:
    """A copy of dataclass ``cfg`` with nested ``changes`` applied.

    Args:
        cfg: a config dataclass instance.
        changes: nested dict (``{"features": {"n_features": 1000}}``) or dotted keys
            (``{"features.n_features": 1000}``).
    Raises:
        ConfigError: for an unknown key, a value of the wrong type or out of its range.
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
            _check_range(fields[key], updates[key], prefix + key)
    out = dataclasses.replace(cfg, **updates)
    if not prefix:
        check_config(out)
    return out


SEED_MAX = 2**31 - 1  # OpenCV's RNG seed is a C int; numpy's generators take any of these


def check_seed(seed: Any) -> int:
    """``seed`` as an int in 0..SEED_MAX, else a ConfigError saying so."""
    integer = isinstance(seed, numbers.Integral) and not isinstance(seed, bool)
    if not integer or not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"seed must be an integer in [0, {SEED_MAX}], got {seed!r}")
    return int(seed)


def check_camera_fits(camera: Any, config: VOConfig) -> None:
    """The features settings leave the camera's image room to detect in.

    ORB finds nothing within ``edge_threshold`` pixels of the border (of every pyramid level),
    so a border that covers the image gives a run without a single keypoint.
    """
    edge, short = config.features.edge_threshold, min(camera.width, camera.height)
    if 2 * edge >= short:
        raise ConfigError(
            f"config key 'features.edge_threshold' ({edge}) leaves no room to detect in a "
            f"{camera.width}x{camera.height} image; it must be under {short // 2}"
        )


def resolve(config: Any) -> VOConfig:
    """A checked VOConfig from None, a VOConfig, a dict of overrides, a preset name or a YAML path.

    A bare name such as ``"realtime"`` (no ``/``, no ``.yaml``) is a preset shipped in
    ``pyvslam/configs/``; an unknown name is a ConfigError listing the presets.
    """
    if config is None:
        return VOConfig()
    if isinstance(config, VOConfig):
        check_config(config)
        return config
    if isinstance(config, (str, Path)):
        from .configs import load_config_source

        return override(VOConfig(), load_config_source(config))
    if isinstance(config, dict):
        return override(VOConfig(), config)
    raise ConfigError(
        f"config must be a VOConfig, a dict of overrides, a preset name or a YAML path, "
        f"got {type(config).__name__}"
    )


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML config file into a dict (an empty file gives {})."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(not_found(p, "config file"))

    class UniqueKeyLoader(yaml.SafeLoader):
        """YAML keeps the last of two equal keys silently; a config file must not have them."""

        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                line = key_node.start_mark.line + 1
                if key in seen:
                    raise ConfigError(
                        f"config file {p}:{line}: key {key!r} is given twice (first on line "
                        f"{seen[key]}); keep one"
                    )
                seen[key] = line
            return super().construct_mapping(node, deep=deep)

    try:
        data = yaml.load(p.read_text(), Loader=UniqueKeyLoader)  # a SafeLoader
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
