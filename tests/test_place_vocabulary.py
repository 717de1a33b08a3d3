"""Vocabulary tree: nearest-centre descent, determinism, save/load, tf-idf, the L1 score and
the shipped vocabulary."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.place._kernels import majority_centres
from pyvslam.place.vocabulary import (
    BowVector,
    Vocabulary,
    VocabularyError,
    default_vocabulary,
    score_l1,
    shared_nodes,
    vocabulary_path,
)
from tests.place_data import landmarks, small_vocabulary, view


@pytest.fixture(scope="module")
def voc() -> Vocabulary:
    return small_vocabulary()


def _hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.unpackbits(np.bitwise_xor(a, b), axis=-1).sum(axis=-1)


def test_each_step_goes_to_the_nearest_child(voc):
    rng = np.random.default_rng(1)
    # Random descriptors (many near-ties) and clustered ones like the training data.
    desc = np.concatenate([rng.integers(0, 256, (150, 32), dtype=np.uint8), landmarks(150, 7)])
    words, _ = voc.quantize(desc)
    path = [voc.quantize(desc, level)[1] for level in range(voc.levels + 1)]
    for i, d in enumerate(desc):
        node = 0
        for level in range(1, voc.levels + 1):
            if voc.n_children[node] == 0:
                break
            children = voc.first_child[node] + np.arange(voc.n_children[node])
            nearest = children[np.argmin(_hamming(voc.centres[children], d))]  # first on ties
            assert path[level][i] == nearest
            node = nearest
        assert voc.n_children[node] == 0  # the walk ends in a leaf ...
        assert words[i] == voc.word_of_node[node]  # ... whose word is reported


def test_tree_structure_is_consistent(voc):
    parents = np.flatnonzero(voc.n_children > 0)
    children = np.concatenate([voc.first_child[p] + np.arange(voc.n_children[p]) for p in parents])
    # Every node but the root is the child of exactly one node, one level further down.
    assert np.array_equal(np.sort(children), np.arange(1, len(voc.centres)))
    level_of_parent = np.repeat(voc.node_level[parents], voc.n_children[parents])
    assert np.array_equal(voc.node_level[children], level_of_parent + 1)
    assert voc.node_level.max() == voc.levels
    assert np.array_equal(np.sort(voc.word_of_node[voc.n_children == 0]), np.arange(voc.n_words))


def test_training_and_transform_are_deterministic(voc):
    again = small_vocabulary()
    for name in ("centres", "n_children", "node_level", "idf"):
        assert np.array_equal(getattr(voc, name), getattr(again, name)), name
    other = small_vocabulary(seed=1)
    assert not np.array_equal(voc.centres, other.centres)
    desc = landmarks(500, seed=5)
    (a, na), (b, nb) = voc.transform(desc), voc.transform(desc.copy())
    assert np.array_equal(a.word_ids, b.word_ids) and np.array_equal(a.weights, b.weights)
    assert np.array_equal(na, nb)


def test_save_load_round_trip(voc, tmp_path):
    path = voc.save(tmp_path / "voc.npz")
    loaded = Vocabulary.load(path)
    assert (loaded.k, loaded.levels) == (voc.k, voc.levels)
    for name in ("centres", "first_child", "n_children", "node_level", "word_of_node", "idf"):
        assert np.array_equal(getattr(voc, name), getattr(loaded, name)), name


def test_load_names_the_bad_file(tmp_path):
    with pytest.raises(VocabularyError, match="missing.npz not found"):
        Vocabulary.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(VocabularyError, match="junk.npz is not a vocabulary"):
        Vocabulary.load(tmp_path / "junk.npz")


def test_transform_is_unit_l1_tf_idf(voc):
    desc = view(landmarks(400, seed=6), 0, seed=6)
    bow, nodes = voc.transform(desc, direct_level=1)
    assert abs(bow.weights.sum() - 1.0) < 1e-12
    assert np.all(np.diff(bow.word_ids) > 0)
    words, _ = voc.quantize(desc)
    raw = np.bincount(words, weights=voc.idf[words], minlength=voc.n_words)
    assert np.allclose(bow.weights, raw[bow.word_ids] / raw.sum(), rtol=0, atol=1e-12)
    assert set(np.unique(voc.node_level[nodes])) <= {1}  # the direct index is at level 1


def test_transform_rejects_non_orb_descriptors(voc):
    with pytest.raises(VocabularyError, match=r"\(N, 32\) uint8"):
        voc.transform(np.zeros((5, 32), np.float32))


def test_l1_score_is_dbow2s():
    rng = np.random.default_rng(2)
    a = BowVector(np.array([1, 4, 7], np.int32), rng.random(3))
    b = BowVector(np.array([2, 4, 7, 9], np.int32), rng.random(4))
    dense_a, dense_b = np.zeros(10), np.zeros(10)
    dense_a[a.word_ids], dense_b[b.word_ids] = a.weights, b.weights
    expected = 1 - 0.5 * np.abs(dense_a / dense_a.sum() - dense_b / dense_b.sum()).sum()
    assert abs(score_l1(a, b) - expected) < 1e-12
    assert abs(score_l1(a, a) - 1.0) < 1e-12
    assert score_l1(a, BowVector(np.array([3], np.int32), np.array([1.0]))) == 0.0


def test_majority_vote_of_three_descriptors():
    desc = np.array(
        [[0b1100_0000] + [0] * 31, [0b1010_0000] + [0] * 31, [0b0000_0001] + [0] * 31], np.uint8
    )
    centres, size = majority_centres(desc, np.zeros(3, np.int64), 1)
    assert size.tolist() == [3]
    assert centres[0, 0] == 0b1000_0000 and not centres[0, 1:].any()  # 2 of 3 set bit 7 only


def test_shipped_vocabulary_loads_and_fits_the_budget():
    path = vocabulary_path()
    assert path.stat().st_size <= 20 * 2**20
    voc = default_vocabulary()
    assert (voc.k, voc.levels) == (10, 5)
    assert voc.n_words > 50_000
    assert np.all(voc.idf >= 0)
    _, nodes = voc.transform(landmarks(200, seed=9))
    assert set(voc.node_level[nodes].tolist()) == {2}  # the default direct index


def test_shared_nodes_pair_the_features_of_each_node():
    a = np.array([5, 3, 5, 9, 3], np.int32)
    b = np.array([3, 7, 5, 5], np.int32)
    pairs = shared_nodes(a, b)
    assert [(ia.tolist(), ib.tolist()) for ia, ib in pairs] == [([1, 4], [0]), ([0, 2], [2, 3])]


def _textured_images(folder, n: int) -> None:
    import cv2

    rng = np.random.default_rng(0)
    folder.mkdir()
    base = cv2.GaussianBlur(rng.integers(0, 256, (240, 320)).astype(np.uint8), (5, 5), 0)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:06d}.png"), np.roll(base, 7 * i, axis=1))


def test_vocabulary_command_trains_and_saves(tmp_path, capsys):
    from pyvslam.cli import main

    _textured_images(tmp_path / "images", 3)
    out = tmp_path / "voc.npz"
    args = ["vocabulary", "--images", str(tmp_path / "images"), "--out", str(out)]
    assert main([*args, "--k", "4", "--levels", "2", "--seed", "3"]) == 0
    voc = Vocabulary.load(out)
    assert (voc.k, voc.levels) == (4, 2) and 4 < voc.n_words <= 16
    assert "descriptors in 3 images" in capsys.readouterr().out
    assert main(["vocabulary", "--images", str(tmp_path / "nowhere"), "--out", str(out)]) == 1
    assert "nowhere not found" in capsys.readouterr().err
