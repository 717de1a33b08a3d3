"""Synthetic ORB-like descriptors for the place-recognition tests.

Descriptors cluster as real ORB ones do: each landmark is a noisy copy of one of a few thousand
random prototypes. A trajectory sees a stream of landmarks: keyframe i sees
``PER_VIEW`` consecutive landmarks from ``i * STRIDE`` on, each with a few bits flipped, so
neighbouring keyframes share most of what they see, as a camera moving through a scene.
"""

from __future__ import annotations

import numpy as np

from pyvslam.place.training import train_vocabulary

PER_VIEW = 300
STRIDE = 100


def flip_bits(desc: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """A copy of (N, 32) uint8 descriptors with each bit flipped with probability ``rate``."""
    bits = np.unpackbits(desc, axis=1)
    bits ^= (rng.random(bits.shape) < rate).astype(np.uint8)
    return np.packbits(bits, axis=1)


N_PROTOTYPES = 4000
PROTOTYPES = np.random.default_rng(12345).integers(0, 256, size=(N_PROTOTYPES, 32), dtype=np.uint8)


def landmarks(n: int, seed: int) -> np.ndarray:
    """(n, 32) uint8 descriptors, each a prototype with 5 % of its bits flipped."""
    rng = np.random.default_rng(seed)
    return flip_bits(PROTOTYPES[rng.integers(0, N_PROTOTYPES, n)], 0.05, rng)


def view(stream: np.ndarray, start: int, seed: int, flip: float = 0.01) -> np.ndarray:
    """What one image sees: ``PER_VIEW`` landmarks from ``start``, bits flipped at ``flip``."""
    return flip_bits(stream[start : start + PER_VIEW], flip, np.random.default_rng(seed))


def revisit(desc: np.ndarray, seed: int) -> np.ndarray:
    """The place seen again: 3 % of bits flipped, 30 % of the features replaced by others."""
    rng = np.random.default_rng(seed)
    out = flip_bits(desc, 0.03, rng)
    swap = rng.random(len(out)) < 0.3
    out[swap] = landmarks(int(swap.sum()), seed=seed + 10_000)
    return out


def small_vocabulary(seed: int = 0):
    """A k=8, 4-level vocabulary trained on 100 views of a landmark stream (a few seconds)."""
    stream = landmarks(100 * STRIDE + PER_VIEW, seed=100)
    images = [view(stream, i * STRIDE, seed=i) for i in range(100)]
    return train_vocabulary(images, k=8, levels=4, seed=seed)
