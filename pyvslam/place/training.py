"""Training a vocabulary tree: hierarchical k-majority clustering of ORB descriptors.

The descriptors are split into ``k`` clusters, each cluster again into ``k``, down to
``levels`` levels (DBoW2's hierarchical k-medians). For binary descriptors the centre of a
cluster is the bitwise majority vote of its members (*k-majority*) and the distance is Hamming.
Each split starts from k-means++ seeds drawn with a seeded generator, so equal inputs and seeds
give byte-identical trees. The idf of a word is ``log(N / n_w)`` over the N training images.

:func:`train_from_images` does the whole job for image folders, with the project's own ORB
extractor, so a vocabulary describes the descriptors the odometry computes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import FeatureConfig
from ..datasets.base import read_image_file, to_gray
from ..datasets.kitti import list_images
from ..datasets.tum import read_rgb_list
from ..errors import DatasetError
from ..frontend.features import OrbExtractor
from ._kernels import kmeanspp_seeds, majority_centres, nearest_centre
from .vocabulary import Vocabulary, VocabularyError, assemble, check_descriptors, words64

log = logging.getLogger(__name__)


def train_vocabulary(
    descriptors_per_image: Sequence[np.ndarray],
    *,
    k: int = 10,
    levels: int = 5,
    max_descriptors: int | None = 200_000,
    seed: int = 0,
    max_iterations: int = 20,
) -> Vocabulary:
    """Train a vocabulary tree by hierarchical k-majority clustering.

    Args:
        descriptors_per_image: one (N_i, 32) uint8 array per training image.
        k: branching factor (>= 2); levels: tree depth (>= 1).
        max_descriptors: the tree is clustered from at most this many descriptors, drawn
            uniformly without replacement (None: all); the idf uses every descriptor.
        seed: seed of the subsample and of the k-means++ seeding; equal seeds give equal trees.
        max_iterations: k-majority iterations per node at most (it stops earlier when no
            descriptor changes cluster).
    Returns:
        The trained vocabulary.
    Raises:
        VocabularyError: no descriptors, or a bad k / levels.
    """
    if k < 2 or levels < 1:
        raise VocabularyError(f"need k >= 2 and levels >= 1, got k={k} levels={levels}")
    images = [check_descriptors(d) for d in descriptors_per_image]
    everything = np.concatenate(images) if images else np.zeros((0, 32), np.uint8)
    if len(everything) == 0:
        raise VocabularyError("no descriptors to train a vocabulary on")
    rng = np.random.default_rng(seed)
    train = everything
    if max_descriptors is not None and len(everything) > max_descriptors:
        pick = np.sort(rng.choice(len(everything), max_descriptors, replace=False))
        train = everything[pick]
    t0 = time.perf_counter()
    centres, n_children, node_level = _build_tree(train, k, levels, rng, max_iterations)
    n_leaves = int((n_children == 0).sum())
    voc = assemble(k, levels, centres, n_children, node_level, np.zeros(n_leaves))
    idf = _idf(voc, images)
    log.info(
        "vocabulary: %d words from %d of %d descriptors in %d images, %.1f s",
        n_leaves,
        len(train),
        len(everything),
        len(images),
        time.perf_counter() - t0,
    )
    return assemble(k, levels, centres, n_children, node_level, idf)


def _build_tree(
    desc: np.ndarray, k: int, levels: int, rng: np.random.Generator, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Breadth-first hierarchical k-majority: (centres, n_children, node_level) per node."""
    centres = [np.zeros(32, np.uint8)]
    n_children = [0]
    node_level = [0]
    frontier = [(0, np.arange(len(desc)))]  # (node row, rows of desc in it), one level
    for level in range(1, levels + 1):
        next_frontier = []
        for node, members in frontier:
            if len(members) <= 1:
                continue  # a single descriptor is its own word already
            groups, group_centres = _split(desc[members], k, rng, max_iterations)
            if len(groups) <= 1:
                continue  # all members equal: no split possible
            n_children[node] = len(groups)
            for rows, centre in zip(groups, group_centres, strict=True):
                next_frontier.append((len(centres), members[rows]))
                centres.append(centre)
                n_children.append(0)
                node_level.append(level)
        frontier = next_frontier
    return np.array(centres, np.uint8), np.array(n_children, np.int32), np.array(node_level)


def _split(
    desc: np.ndarray, k: int, rng: np.random.Generator, max_iterations: int
) -> tuple[list[np.ndarray], np.ndarray]:
    """k-majority clustering of one node's descriptors: (member rows per cluster, centres).

    At most ``k`` descriptors become one cluster each (as DBoW2). Empty clusters are dropped;
    the rest keep the order of their seeds.
    """
    if len(desc) <= k:
        return [np.array([i]) for i in range(len(desc))], desc.copy()
    first = int(rng.integers(len(desc)))
    seeds = kmeanspp_seeds(words64(desc), first, rng.random(k - 1))
    centres = np.ascontiguousarray(desc[seeds])
    label, _ = nearest_centre(words64(desc), words64(centres))
    for _ in range(max_iterations):
        centres, size = majority_centres(desc, label, len(centres))
        centres = centres[size > 0]
        new_label, _ = nearest_centre(words64(desc), words64(centres))
        if len(centres) == len(size) and np.array_equal(new_label, label):
            break
        label = new_label
    # The final labels go with the final centres: every member sits in its nearest centre.
    label, _ = nearest_centre(words64(desc), words64(centres))
    order = np.argsort(label, kind="stable")
    bounds = np.searchsorted(label[order], np.arange(len(centres) + 1))
    groups = [order[bounds[c] : bounds[c + 1]] for c in range(len(centres))]
    used = [c for c in range(len(centres)) if len(groups[c]) > 0]
    return [groups[c] for c in used], centres[used]


def _idf(voc: Vocabulary, images: list[np.ndarray]) -> np.ndarray:
    """``log(N / n_w)`` per word over the N images; a word no image holds gets 0."""
    images_with = np.zeros(voc.n_words, np.int64)
    for desc in images:
        if len(desc):
            words, _ = voc.quantize(desc)
            images_with[np.unique(words)] += 1
    idf = np.zeros(voc.n_words)
    seen = images_with > 0
    idf[seen] = np.log(len(images) / images_with[seen])
    # Rounded to what a saved file holds (float32), so that loading gives the same vocabulary.
    return idf.astype(np.float32).astype(np.float64)


# ---- from image folders ---------------------------------------------------------------------


@dataclass(frozen=True)
class TrainingSummary:
    """What a vocabulary was trained on, for its card.

    Attributes:
        images: the image files used, in order.
        n_descriptors: ORB descriptors extracted from them.
        n_clustered: of those, the ones the tree was clustered from.
        n_words: leaves of the trained tree.
        extract_s, train_s: seconds spent extracting ORB and training (idf included).
    """

    images: tuple[Path, ...]
    n_descriptors: int
    n_clustered: int
    n_words: int
    extract_s: float
    train_s: float


def list_training_images(path: str | Path, step: int = 1) -> list[Path]:
    """The image files of a folder or sequence, every ``step``-th.

    A TUM folder gives the images its ``rgb.txt`` lists, a KITTI sequence folder its left
    camera (``image_0/``), a clip folder its ``images/``; any other folder its own image
    files, sorted by name (a synthetic clip's ``mask/`` is never read). A file is one image.

    Raises:
        DatasetError: the path is missing or holds no images.
    """
    path = Path(path)
    if step < 1:
        raise VocabularyError(f"step must be >= 1, got {step}")
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DatasetError(f"image folder or sequence {path} not found")
    if (path / "rgb.txt").is_file():
        paths = read_rgb_list(path / "rgb.txt")[1]
    elif (path / "image_0").is_dir():
        paths = list_images(path / "image_0")
    elif (path / "images").is_dir():
        paths = list_images(path / "images")
    else:
        paths = list_images(path)
    return paths[::step]


def extract_descriptors(
    images: Sequence[Path], config: FeatureConfig | None = None
) -> list[np.ndarray]:
    """ORB descriptors of each image, by the odometry's own extractor (repeated texture out).

    Args:
        images: image files (colour is converted to gray).
        config: feature settings (default: the odometry's defaults).
    Returns:
        One (N_i, 32) uint8 array per image.
    """
    extractor = OrbExtractor(config or FeatureConfig())
    out = []
    for path in images:
        gray = to_gray(read_image_file(path), str(path))
        out.append(extractor.detect_distinct(gray)[0].descriptors)
    return out


def train_from_images(
    paths: Sequence[str | Path],
    *,
    k: int = 10,
    levels: int = 5,
    max_descriptors: int | None = 200_000,
    seed: int = 0,
    step: int = 1,
    features: FeatureConfig | None = None,
) -> tuple[Vocabulary, TrainingSummary]:
    """Train a vocabulary on the ORB descriptors of image folders and sequences.

    Args:
        paths: folders, sequences or image files (see :func:`list_training_images`).
        k, levels, max_descriptors, seed: as :func:`train_vocabulary`.
        step: every ``step``-th image of each path is used.
        features: ORB settings (default: the odometry's).
    Returns:
        (the vocabulary, what it was trained on).
    """
    images = [img for p in paths for img in list_training_images(p, step)]
    t0 = time.perf_counter()
    descriptors = extract_descriptors(images, features)
    t1 = time.perf_counter()
    voc = train_vocabulary(
        descriptors, k=k, levels=levels, max_descriptors=max_descriptors, seed=seed
    )
    t2 = time.perf_counter()
    n = sum(len(d) for d in descriptors)
    summary = TrainingSummary(
        images=tuple(images),
        n_descriptors=n,
        n_clustered=n if max_descriptors is None else min(n, max_descriptors),
        n_words=voc.n_words,
        extract_s=t1 - t0,
        train_s=t2 - t1,
    )
    return voc, summary
