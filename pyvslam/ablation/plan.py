"""What an ablation runs: the filter grammar, one job per (sequence, filter, seed), presets.

The filter grammar of ``--filters`` (a comma cannot both separate filters and separate the
values of ``classes=5,6``, so values use ``+``)::

    filters := filter ("," filter)*           none,ggcm,yolo
    filter  := name [":" arg (";" arg)*]      ggcm:classes=5+6;l=16
    name    := none | ggcm | yolo | module:Class
    arg     := key "=" value                  "+" in a value stands for "," (classes=5+6 -> "5,6")

``--filters`` may also be given several times; the lists are joined. A filter's *label* is its
canonical spelling (``ggcm:classes=5+6``): it names the filter in tables, plots and folders.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError

BUILTIN_FILTERS = ("none", "ggcm", "yolo", "keep_all", "synth_mask")

GRAMMAR_HELP = (
    "comma-separated filters; a filter's arguments follow ':' separated by ';', and '+' stands "
    "for ',' inside a value: none,ggcm,ggcm:classes=5+6;l=16,yolo:classes=6 "
    "(quote it in a shell; the option may be repeated)"
)


@dataclass(frozen=True)
class FilterSpec:
    """One filter of an ablation.

    Attributes:
        name: ``none``, ``ggcm``, ``yolo`` or ``module:Class`` (what :func:`pyvslam.run` takes).
        args: ``key=value`` strings for the filter, values as the filter reads them (``"5,6"``).
    """

    name: str
    args: tuple[tuple[str, str], ...] = ()

    @property
    def label(self) -> str:
        """The canonical spelling, e.g. ``ggcm:classes=5+6;l=16``."""
        if not self.args:
            return self.name
        return self.name + ":" + ";".join(f"{k}={v.replace(',', '+')}" for k, v in self.args)

    @property
    def args_dict(self) -> dict[str, str]:
        return dict(self.args)


def _parse_args(text: str, whole: str) -> tuple[tuple[str, str], ...]:
    out: list[tuple[str, str]] = []
    for item in text.split(";"):
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ConfigError(
                f"filter {whole!r}: argument {item!r} must look like key=value; {GRAMMAR_HELP}"
            )
        if key.strip() in dict(out):
            raise ConfigError(f"filter {whole!r}: argument {key.strip()!r} given twice")
        out.append((key.strip(), value.strip().replace("+", ",")))
    return tuple(out)


def parse_filter(text: str) -> FilterSpec:
    """One filter: ``ggcm``, ``ggcm:classes=6``, ``pkg.mod:Class`` or ``pkg.mod:Class:k=v``.

    After a built-in name, everything past ``:`` is arguments. Otherwise the segment after the
    first ``:`` is the class of a ``module:Class`` filter, unless it holds ``=``.
    """
    text = text.strip()
    if not text:
        raise ConfigError(f"empty filter name; {GRAMMAR_HELP}")
    head, _, rest = text.partition(":")
    name, args_text = head, rest
    first, _, after = rest.partition(":")
    if rest and head not in BUILTIN_FILTERS and "=" not in first:
        name, args_text = f"{head}:{first}", after
    if ":" not in name and name not in BUILTIN_FILTERS:
        raise ConfigError(
            f"unknown filter {name!r} in {text!r}; use {', '.join(BUILTIN_FILTERS[:3])} "
            f"or module:Class; {GRAMMAR_HELP}"
        )
    args = _parse_args(args_text, text) if args_text else ()
    if name == "none" and args:
        raise ConfigError(f"filter 'none' takes no arguments, got {text!r}")
    return FilterSpec(name=name, args=args)


def parse_filters(values: str | list[str]) -> list[FilterSpec]:
    """Every filter of ``--filters`` (one string or the strings of a repeated option), in order.

    Raises:
        ConfigError: a malformed filter, or the same filter twice.
    """
    items = [values] if isinstance(values, str) else list(values)
    specs = [parse_filter(part) for item in items for part in item.split(",")]
    labels = [s.label for s in specs]
    dupes = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dupes:
        raise ConfigError(f"--filters names {dupes} more than once")
    if not specs:
        raise ConfigError(f"--filters is empty; {GRAMMAR_HELP}")
    return specs


def safe_name(text: str) -> str:
    """A folder name for a sequence or filter label (``ggcm:classes=5+6`` -> ``ggcm_classes=5+6``)."""
    return re.sub(r"[^A-Za-z0-9_.=+,-]+", "_", text).strip("_") or "_"


@dataclass(frozen=True)
class Job:
    """One VO run of an ablation.

    Attributes:
        sequence: sequence name as given (``KITTI/07``).
        filter: the filter.
        run: 0-based run index; runs of every filter with the same index share ``seed``.
        seed: the run's seed.
        folder: the run's results folder, relative to the ablation folder.
    """

    sequence: str
    filter: FilterSpec
    run: int
    seed: int

    @property
    def folder(self) -> str:
        return f"runs/{safe_name(self.sequence)}/{safe_name(self.filter.label)}/run{self.run:02d}"

    @property
    def key(self) -> str:
        return f"{self.sequence} [{self.filter.label}] run {self.run} (seed {self.seed})"


@dataclass(frozen=True)
class Plan:
    """Every job of an ablation and the settings shared by all of them.

    Attributes:
        sequences: sequence names, in report order.
        filters: filters, in report order (the baseline ``none`` first when present).
        runs: runs per (sequence, filter); run ``i`` uses seed ``base_seed + i``.
        base_seed: the seed of run 0.
        data_root: the dataset folder (None: pyvslam's default).
        max_frames: stop each run after this many frames (None: the whole sequence).
        config: config overrides given to every run (``{"features.n_features": "1500"}``).
    """

    sequences: tuple[str, ...]
    filters: tuple[FilterSpec, ...]
    runs: int
    base_seed: int = 0
    data_root: str | None = None
    max_frames: int | None = None
    config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ConfigError(f"--runs must be at least 1, got {self.runs}")
        if not self.sequences:
            raise ConfigError("an ablation needs at least one --seq")
        if self.max_frames is not None and self.max_frames < 2:
            raise ConfigError(f"--max-frames must be at least 2, got {self.max_frames}")
        folders = {safe_name(f.label) for f in self.filters}
        if len(folders) != len(self.filters):
            raise ConfigError("two filters map to the same folder name; spell them differently")

    def jobs(self) -> list[Job]:
        """Run-major order, so an interrupted ablation has every filter at the same run count."""
        return [
            Job(seq, flt, run, self.base_seed + run)
            for run in range(self.runs)
            for seq in self.sequences
            for flt in self.filters
        ]

    def fixed_settings(self) -> dict[str, Any]:
        """The settings that change a run's numbers: a resumed ablation must keep them."""
        return {"base_seed": self.base_seed, "max_frames": self.max_frames,
                "config": dict(self.config)}

    def as_dict(self) -> dict[str, Any]:
        return {"sequences": list(self.sequences), "filters": [f.label for f in self.filters],
                "runs": self.runs, "data_root": self.data_root, **self.fixed_settings()}


# Named combinations (like hloc's confs). Every value can still be overridden on the command line.
PRESETS: dict[str, dict[str, Any]] = {
    # CI: two short runs of each of two filters on the 51-frame KITTI 06 clip. The filter drops
    # class 1 only: the paper's class 6 leaves a third of the keypoints on this street clip,
    # too few to initialize reliably within 15 frames (benchmarks/RESULTS.md).
    "smoke": {
        "sequences": ["KITTI/06"], "filters": "none,ggcm:classes=1", "runs": 2, "max_frames": 15,
    },
    # Every shared clip, the three filters, the paper's 11 runs.
    "shared": {
        "sequences": ["KITTI/07", "KITTI/06", "TUM/fr3_long_office_household_sparse",
                      "TUM/fr2_desk_sparse"],
        "filters": "none,ggcm,yolo", "runs": 11, "max_frames": None,
    },
    # The paper's Tables 3-4: one class at a time, the six-class filter, all classes.
    "classes": {
        "sequences": ["KITTI/07"],
        "filters": "none," + ",".join(f"ggcm:classes={c}" for c in range(1, 7))
        + ",ggcm:classes=all",
        "runs": 11, "max_frames": None,
    },
}


def plan_from_options(*, preset: str | None = None, sequences: list[str] | None = None,
                      filters: list[str] | None = None, runs: int | None = None,
                      base_seed: int = 0, max_frames: int | None = None,
                      data_root: str | None = None, config: dict[str, Any] | None = None) -> Plan:
    """A :class:`Plan` from command-line style options; given options override the preset.

    Args:
        preset: a name in :data:`PRESETS`, or None.
        sequences: names, each possibly comma-separated (``["KITTI/07,KITTI/06"]``).
        filters: ``--filters`` strings (see the module's grammar); default ``none,ggcm``.
        runs: runs per (sequence, filter); default 11 (the paper's count).
        max_frames: frames per run; 0 means the whole sequence.
    """
    base: dict[str, Any] = {"sequences": [], "filters": "none,ggcm", "runs": 11,
                            "max_frames": None}
    if preset is not None:
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}")
        base.update(PRESETS[preset])
    seqs = [s.strip() for item in (sequences or []) for s in item.split(",") if s.strip()]
    if max_frames is not None:
        base["max_frames"] = max_frames or None
    return Plan(
        sequences=tuple(seqs or base["sequences"]),
        filters=tuple(parse_filters(filters or base["filters"])),
        runs=runs if runs is not None else base["runs"], base_seed=base_seed,
        data_root=data_root, max_frames=base["max_frames"], config=dict(config or {}),
    )
