"""A bag-of-binary-words vocabulary for ORB descriptors, as DBoW2 (Galvez-Lopez and Tardos, 2012).

A vocabulary tree is trained once, offline, by hierarchical k-majority clustering
(:mod:`pyvslam.place.training`). The leaves are the *words*. An image's descriptors then become a sparse vector over the
words (:meth:`Vocabulary.transform`): each descriptor walks from the root into the nearest
child at every level, its leaf's weight is the word's idf, ``log(N / n_w)`` over the N training
images of which ``n_w`` contain the word, and the vector is normalized to unit L1 norm.

Two images are compared by DBoW2's L1 score (:func:`score_l1`), 1 for equal vectors and 0 for
vectors without a common word. The node each descriptor passed at a chosen level (the *direct
index*) groups descriptors that may match, so a matcher compares only those.

>>> voc = default_vocabulary()                       # doctest: +SKIP
>>> bow, nodes = voc.transform(keypoints.descriptors)  # BowVector, (N,) int32
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import PyVslamError
from ._kernels import descend_tree

log = logging.getLogger(__name__)

VOCABULARY_FILE = "orb_k10_l5.npz"  # the shipped vocabulary, in data/vocabulary/
DIRECT_LEVEL = 2  # default level of the direct index (see Vocabulary.transform)
_FORMAT = 1  # bumped when the arrays of a saved vocabulary change meaning


class VocabularyError(PyVslamError):
    """A vocabulary file is missing or malformed, or training input is unusable."""


@dataclass(frozen=True)
class BowVector:
    """A sparse bag-of-words vector.

    Attributes:
        word_ids: (M,) int32 word ids, sorted ascending, unique.
        weights: (M,) float64 tf-idf weights, summing to 1 (an empty vector sums to 0).
    """

    word_ids: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        if self.word_ids.shape != self.weights.shape or self.word_ids.ndim != 1:
            raise ValueError(
                f"word_ids {self.word_ids.shape} and weights {self.weights.shape} must be "
                "1-D of one length"
            )

    def __len__(self) -> int:
        return len(self.word_ids)

    def as_dict(self) -> dict[int, float]:
        """``{word id: weight}``."""
        return dict(zip(self.word_ids.tolist(), self.weights.tolist(), strict=True))


def score_l1(a: BowVector, b: BowVector) -> float:
    """DBoW2's L1 score ``1 - 0.5 * | a/|a| - b/|b| |_1``, in [0, 1].

    Only common words contribute: with unit vectors ``|x - y| = x + y - (x + y - |x - y|)``,
    and the terms of words in one vector alone sum to that vector's remaining mass.
    """
    na, nb = a.weights.sum(), b.weights.sum()
    if na <= 0 or nb <= 0:
        return 0.0
    _, ia, ib = np.intersect1d(a.word_ids, b.word_ids, assume_unique=True, return_indices=True)
    x, y = a.weights[ia] / na, b.weights[ib] / nb
    return float(0.5 * np.sum(x + y - np.abs(x - y)))


def shared_nodes(nodes_a: np.ndarray, nodes_b: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per direct-index node that both images use, the features of each there.

    ORB-SLAM's ``SearchByBoW`` compares descriptors only within such a node.

    Args:
        nodes_a, nodes_b: (N_a,), (N_b,) node rows from :meth:`Vocabulary.transform`.
    Returns:
        [(indices into a, indices into b)], one pair of int64 arrays per shared node, in
        ascending node order.
    """
    out = []
    order_a, order_b = np.argsort(nodes_a, kind="stable"), np.argsort(nodes_b, kind="stable")
    sa, sb = nodes_a[order_a], nodes_b[order_b]
    for node in np.intersect1d(sa, sb):
        ia = order_a[np.searchsorted(sa, node, "left") : np.searchsorted(sa, node, "right")]
        ib = order_b[np.searchsorted(sb, node, "left") : np.searchsorted(sb, node, "right")]
        out.append((ia, ib))
    return out


@dataclass(frozen=True)
class Vocabulary:
    """A trained vocabulary tree, stored breadth first with each node's children contiguous.

    Attributes:
        k: branching factor; levels: depth of the tree (the root is level 0, leaves at most
            ``levels``).
        centres: (M, 32) uint8 node centres (row 0 is the root and unused).
        first_child: (M,) int32 row of a node's first child (-1 for a leaf).
        n_children: (M,) int32 number of children (0 for a leaf).
        node_level: (M,) int32 level of each node.
        word_of_node: (M,) int32 word id of a leaf, -1 for an inner node.
        idf: (W,) float64 inverse document frequency of each word.
    """

    k: int
    levels: int
    centres: np.ndarray
    first_child: np.ndarray
    n_children: np.ndarray
    node_level: np.ndarray
    word_of_node: np.ndarray
    idf: np.ndarray

    def __post_init__(self) -> None:
        m = len(self.centres)
        for name in ("first_child", "n_children", "node_level", "word_of_node"):
            if getattr(self, name).shape != (m,):
                raise VocabularyError(f"vocabulary array {name} must have shape ({m},)")
        if self.centres.shape[1:] != (32,) or self.centres.dtype != np.uint8:
            raise VocabularyError("vocabulary centres must be (M, 32) uint8")
        if self.idf.shape != (int((self.word_of_node >= 0).sum()),):
            raise VocabularyError("vocabulary idf must hold one weight per leaf")

    @property
    def _centres64(self) -> np.ndarray:
        return words64(self.centres)

    @property
    def n_words(self) -> int:
        return len(self.idf)

    def quantize(self, descriptors: np.ndarray, level: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The word of each descriptor, and the node it passed at ``level``.

        Args:
            descriptors: (N, 32) uint8 ORB descriptors.
            level: tree level (0 = root) of the direct-index node.
        Returns:
            (words (N,) int32, nodes (N,) int32 node rows at ``level``).
        """
        desc = check_descriptors(descriptors)
        leaf, nodes = descend_tree(
            words64(desc), self._centres64, self.first_child, self.n_children, level
        )
        return self.word_of_node[leaf], nodes

    def transform(
        self, descriptors: np.ndarray, direct_level: int | None = None
    ) -> tuple[BowVector, np.ndarray]:
        """The L1-normalized tf-idf vector of one image, and its direct index.

        Args:
            descriptors: (N, 32) uint8 ORB descriptors of one image.
            direct_level: tree level (0 = root) of the direct index; default
                :data:`DIRECT_LEVEL` (level 2: 100 nodes for k = 10, as ORB-SLAM's index four
                levels up from the leaves of its six-level tree)
        Returns:
            (bow, nodes): the vector, and (N,) int32 the node row each descriptor passed at
            ``direct_level``; descriptors sharing a node are the ones worth matching.
        """
        level = min(DIRECT_LEVEL, self.levels) if direct_level is None else direct_level
        words, nodes = self.quantize(descriptors, level)
        weights = self.idf[words]
        keep = weights > 0  # a word seen in every training image says nothing
        ids, inverse = np.unique(words[keep], return_inverse=True)
        summed = np.bincount(inverse, weights=weights[keep], minlength=len(ids))
        total = summed.sum()
        bow = BowVector(ids.astype(np.int32), summed / total if total > 0 else summed)
        return bow, nodes

    def save(self, path: str | Path) -> Path:
        """Write the vocabulary as a compressed ``.npz``; returns the path written."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            format=np.int32(_FORMAT),
            k=np.int32(self.k),
            levels=np.int32(self.levels),
            centres=self.centres,
            n_children=self.n_children.astype(np.uint16),
            node_level=self.node_level.astype(np.uint8),
            idf=self.idf.astype(np.float32),  # training rounds idf to float32 already
        )
        tmp.replace(path)  # a reader never sees half a file
        return path

    @classmethod
    def load(cls, path: str | Path) -> Vocabulary:
        """Read a vocabulary written by :meth:`save`.

        Raises:
            VocabularyError: the file is missing, not a vocabulary, or of another format.
        """
        path = Path(path)
        if not path.is_file():
            raise VocabularyError(f"vocabulary file {path} not found")
        try:
            with np.load(path) as z:
                if int(z["format"]) != _FORMAT:
                    raise VocabularyError(
                        f"{path}: vocabulary format {int(z['format'])}, expected {_FORMAT}"
                    )
                arrays = {name: z[name] for name in ("centres", "n_children", "node_level", "idf")}
                k, levels = int(z["k"]), int(z["levels"])
        except (OSError, ValueError, KeyError) as exc:
            raise VocabularyError(f"{path} is not a vocabulary .npz file: {exc}") from exc
        return assemble(
            k,
            levels,
            arrays["centres"],
            arrays["n_children"],
            arrays["node_level"],
            arrays["idf"].astype(np.float64),
        )


def assemble(
    k: int,
    levels: int,
    centres: np.ndarray,
    n_children: np.ndarray,
    node_level: np.ndarray,
    idf: np.ndarray,
) -> Vocabulary:
    """A vocabulary from its breadth-first arrays: first children and word ids follow."""
    n_children = n_children.astype(np.int32)
    # Breadth first with contiguous children: node i's children start after the root and all
    # children of nodes before i.
    starts = 1 + np.concatenate([[0], np.cumsum(n_children)[:-1]]).astype(np.int32)
    first_child = np.where(n_children > 0, starts, -1).astype(np.int32)
    leaves = n_children == 0
    word_of_node = np.full(len(centres), -1, np.int32)
    word_of_node[leaves] = np.arange(int(leaves.sum()), dtype=np.int32)
    return Vocabulary(
        k=k,
        levels=levels,
        centres=np.ascontiguousarray(centres, np.uint8),
        first_child=first_child,
        n_children=n_children,
        node_level=node_level.astype(np.int32),
        word_of_node=word_of_node,
        idf=idf,
    )


def words64(desc: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 rows viewed as (N, 4) uint64, for the compiled distances (no copy)."""
    return np.ascontiguousarray(desc).view(np.uint64)


def check_descriptors(descriptors: np.ndarray) -> np.ndarray:
    d = np.asarray(descriptors)
    if d.ndim != 2 or d.shape[1] != 32 or d.dtype != np.uint8:
        raise VocabularyError(f"descriptors must be (N, 32) uint8, got {d.shape} {d.dtype}")
    return np.ascontiguousarray(d)


# ---- the shipped vocabulary --------------------------------------------------------------------


def vocabulary_path(name: str = VOCABULARY_FILE) -> Path:
    """Where the shipped vocabulary ``name`` lies: ``data/vocabulary/`` of the repository, or
    its copy inside an installed wheel (:func:`~pyvslam.datasets.registry.shipped_path`).

    Raises:
        VocabularyError: the file is not there.
    """
    from ..datasets.registry import shipped_path

    path = shipped_path("vocabulary", name)
    if not path.is_file():
        raise VocabularyError(
            f"vocabulary {name} not found at {path}; train one with "
            "`python -m pyvslam vocabulary --images DIR --out FILE`"
        )
    return path


def default_vocabulary() -> Vocabulary:
    """The vocabulary shipped in ``data/vocabulary/`` (see its CARD.md)."""
    return Vocabulary.load(vocabulary_path())
