"""A sequence with some of its frames replaced by black images: a camera covered for a moment,
a tunnel's exit into the sun, a dropped video stream. Relocalization is measured with it."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .base import Sequence


def parse_frames(spec: str) -> tuple[int, int]:
    """``"60-64"`` -> (60, 64), both included; ``"60"`` -> (60, 60)."""
    text = str(spec).strip()
    first, sep, last = text.partition("-")
    try:
        a, b = int(first), int(last) if sep else int(first)
    except ValueError:
        raise ConfigError(f"blackout {spec!r}: expected FIRST-LAST frame numbers, e.g. 60-64")
    if a < 0 or b < a:
        raise ConfigError(f"blackout {spec!r}: expected 0 <= FIRST <= LAST")
    return a, b


class BlackedOut(Sequence):
    """``sequence`` with frames ``first`` to ``last`` (both included) all black.

    Timestamps, camera and ground truth are the sequence's own, so the run is evaluated
    against the same truth as the uninterrupted one.
    """

    def __init__(self, sequence: Sequence, first: int, last: int) -> None:
        if not 0 <= first <= last < len(sequence):
            raise ConfigError(
                f"blackout {first}-{last}: {sequence.name} has frames 0..{len(sequence) - 1}"
            )
        self.inner, self.first, self.last = sequence, first, last
        self.name = sequence.name
        self.camera = sequence.camera
        self.timestamps = sequence.timestamps
        self.ground_truth = sequence.ground_truth
        self.family = sequence.family
        self.blackout = [first, last]

    def _read_image(self, index: int) -> np.ndarray:
        if self.first <= index <= self.last:
            return np.zeros((self.camera.height, self.camera.width), np.uint8)
        return self.inner._read_image(index)

    def check_setup(self, tries: int = 10) -> None:
        self.inner.check_setup(tries)
