"""Named configuration presets (YAML files in this folder) and their lookup.

A preset is a YAML file of overrides, like any ``--config`` file, shipped with the package:
``--config realtime`` reads ``pyvslam/configs/realtime.yaml``. A value with a ``/`` or ending in
``.yaml``/``.yml`` is always a path, so a local file never hides behind a preset name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..config import load_yaml
from ..errors import ConfigError

PRESETS_DIR = Path(__file__).resolve().parent


def preset_names() -> list[str]:
    """The names of the shipped presets, sorted (``realtime``, ...)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.yaml"))


def is_preset_name(spec: str | Path) -> bool:
    """Whether ``spec`` is written as a bare preset name rather than a file path."""
    text = str(spec)
    return "/" not in text and "\\" not in text and not text.endswith((".yaml", ".yml"))


def load_config_source(spec: str | Path) -> dict[str, Any]:
    """The overrides of a preset name or of a YAML file path.

    Args:
        spec: a bare preset name (``realtime``) or a path to a YAML file.
    Returns:
        Nested dict of overrides for :func:`pyvslam.config.override`.
    Raises:
        ConfigError: an unknown preset name (the message lists the presets), or a missing or
            malformed file.
    """
    if is_preset_name(spec):
        path = PRESETS_DIR / f"{spec}.yaml"
        if not path.is_file():
            names = ", ".join(preset_names())
            raise ConfigError(
                f"unknown config preset {str(spec)!r}; presets: {names} "
                f"(or give a path to a YAML file)"
            )
        return load_yaml(path)
    return load_yaml(spec)
