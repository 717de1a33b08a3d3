"""Keyframe database: retrieval of a keyframe's own and revisited images, and ORB-SLAM's loop
and relocalization candidate logic on a synthetic trajectory that comes back to its start."""

from __future__ import annotations

import numpy as np
import pytest

from pyvslam.config import FeatureConfig
from pyvslam.frontend.features import OrbExtractor
from pyvslam.place.database import (
    ConsistentGroup,
    KeyframeDatabase,
    check_consistency,
    loop_candidates,
    relocalization_candidates,
)
from pyvslam.place.vocabulary import default_vocabulary, score_l1
from tests.place_data import PER_VIEW, STRIDE, landmarks, revisit, small_vocabulary, view

N_PLACES = 30


@pytest.fixture(scope="module")
def voc():
    return small_vocabulary()


@pytest.fixture(scope="module")
def places():
    """30 places that share no landmark."""
    stream = landmarks(N_PLACES * PER_VIEW, seed=300)
    return [view(stream, i * PER_VIEW, seed=i) for i in range(N_PLACES)]


def _database(voc, descs) -> KeyframeDatabase:
    db = KeyframeDatabase()
    for i, d in enumerate(descs):
        db.add(i, voc.transform(d)[0])
    return db


def test_own_image_comes_first_with_score_one(voc, places):
    db = _database(voc, places)
    for i, d in enumerate(places):
        ranked = db.query(voc.transform(d)[0], n=3)
        assert ranked[0][0] == i
        assert abs(ranked[0][1] - 1.0) < 1e-12


def test_query_scores_equal_the_l1_score(voc, places):
    db = _database(voc, places)
    bow = voc.transform(revisit(places[4], seed=1))[0]
    ranked = db.query(bow, n=N_PLACES)
    for kf, score in ranked:
        assert abs(score - score_l1(bow, db.bow(kf))) < 1e-12
    assert [s for _, s in ranked] == sorted((s for _, s in ranked), reverse=True)


def test_revisited_place_ranks_first(voc, places):
    db = _database(voc, places)
    for i in range(N_PLACES):
        ranked = db.query(voc.transform(revisit(places[i], seed=i))[0], n=2)
        assert ranked[0][0] == i
        assert ranked[0][1] > 1.6 * ranked[1][1]  # measured: 2.4x the runner-up at least


def test_remove_forgets_a_keyframe(voc, places):
    db = _database(voc, places)
    bow = db.bow(7)
    db.remove(7)
    db.remove(7)  # twice: ignored
    assert len(db) == N_PLACES - 1 and 7 not in db
    assert all(kf != 7 for kf, _ in db.query(bow, n=N_PLACES))
    db.add(7, bow)
    assert db.query(bow, n=1)[0][0] == 7


# A trajectory of 40 keyframes along a stream of landmarks; after keyframe 35 the camera goes
# unseen for a while and keyframes 36-39 come back to where keyframes 0-3 were.
N_KF = 40
FIRST_REVISIT = 36


def _trajectory() -> tuple[list[np.ndarray], dict[int, list[tuple[int, float]]]]:
    """Descriptors per keyframe, and covisibility: shared map points of overlapping views."""
    stream = landmarks(N_KF * STRIDE + PER_VIEW, seed=400)
    descs = [view(stream, i * STRIDE, seed=1000 + i) for i in range(FIRST_REVISIT)]
    descs += [
        revisit(view(stream, (i - FIRST_REVISIT) * STRIDE, seed=2000 + i), seed=i)
        for i in range(FIRST_REVISIT, N_KF)
    ]
    # Revisits make new map points (the loop is not closed yet): their map ids leave a gap.
    first_id = [i * STRIDE if i < FIRST_REVISIT else (i + 10) * STRIDE for i in range(N_KF)]

    def shared(i: int, j: int) -> int:
        return max(0, PER_VIEW - abs(first_id[i] - first_id[j]))

    cov = {
        i: [(j, float(shared(i, j))) for j in range(N_KF) if j != i and shared(i, j) > 0]
        for i in range(N_KF)
    }
    return descs, cov


def test_loop_candidates_as_keyframes_arrive(voc):
    """Each keyframe queries the keyframes before it, then joins them, as in a live run."""
    descs, cov = _trajectory()
    db = KeyframeDatabase()
    found = {}
    for query, desc in enumerate(descs):
        bow = voc.transform(desc)[0]
        found[query] = [kf for kf, _ in loop_candidates(db, query, bow, cov)]
        db.add(query, bow)
    # New ground: nothing earlier beats the query's neighbours.
    assert all(found[q] == [] for q in range(FIRST_REVISIT))
    # Back at the start: one candidate each time, the keyframe whose place it revisits; but
    # the first revisit has no covisible keyframe yet, so no score to beat (ORB-SLAM's floor
    # is then 1) and no candidate.
    assert [found[q] for q in range(FIRST_REVISIT, N_KF)] == [[], [1], [2], [3]]


def test_covisible_keyframes_are_never_candidates(voc):
    descs, cov = _trajectory()
    db = _database(voc, descs)
    # Without the bars on shared words, score and group, many qualify, but none covisible.
    found = loop_candidates(
        db, 38, db.bow(38), cov, min_score=0.0, min_common_ratio=0.0, group_ratio=0.0
    )
    assert found[0][0] == 2
    assert len(found) > 3
    assert all(kf < FIRST_REVISIT for kf, _ in found)


def test_relocalization_candidates_include_the_place(voc, places):
    db = _database(voc, places)
    cov = {i: [(i + 1, 10.0)] for i in range(N_PLACES - 1)}
    found = relocalization_candidates(db, voc.transform(revisit(places[12], 3))[0], cov)
    assert found[0][0] == 12
    assert callable(cov.get) and found == relocalization_candidates(
        db, voc.transform(revisit(places[12], 3))[0], lambda kf: cov[kf]
    )  # a dict and a callable are the same covisibility


def test_consistency_accepts_at_the_fourth_overlapping_query():
    cov = {i: [(j, 1.0) for j in (i - 1, i + 1)] for i in range(40)}
    groups: list[ConsistentGroup] = []
    accepted_at = []
    # Candidates of consecutive queries: 5, 6, 7, 8 (overlapping groups), then far away.
    for step, candidates in enumerate([[5], [6], [7], [8], [30]]):
        groups, accepted = check_consistency(groups, candidates, cov)
        accepted_at.append(accepted)
    assert accepted_at == [[], [], [], [8], []]
    assert [g.count for g in groups] == [0]  # the far candidate started a new run


def test_consistency_resets_after_a_gap():
    cov = {i: [(j, 1.0) for j in (i - 1, i + 1)] for i in range(40)}
    groups: list[ConsistentGroup] = []
    for candidates in ([5], [6], [], [7], [8]):  # a query without candidates breaks the run
        groups, accepted = check_consistency(groups, candidates, cov)
        assert accepted == []
    assert [g.count for g in groups] == [1]


def test_kitti_frames_retrieve_themselves_and_a_perturbed_copy(shared_data):
    from pyvslam.datasets import open_sequence

    voc = default_vocabulary()
    seq = open_sequence("KITTI/07", data_root=shared_data)
    extractor = OrbExtractor(FeatureConfig())
    frames = list(range(0, 160, 10))
    db = KeyframeDatabase()
    for i in frames:
        db.add(i, voc.transform(extractor.detect_distinct(seq.frame(i).image)[0].descriptors)[0])
    for i in frames:
        assert db.query(db.bow(i), n=1)[0][0] == i
    # The same place under other light and noise, 3 px off: still the first.
    rng = np.random.default_rng(0)
    for i in (30, 90, 150):
        image = seq.frame(i).image.astype(np.float64)
        image = np.roll(image * 0.8 + 20, 3, axis=1) + rng.normal(0, 3, image.shape)
        copy = np.clip(image, 0, 255).astype(np.uint8)
        bow = voc.transform(extractor.detect_distinct(copy)[0].descriptors)[0]
        ranked = db.query(bow, n=2)
        assert ranked[0][0] == i
        assert ranked[0][1] > 2.6 * ranked[1][1]  # measured: 4.0x the runner-up at least
    # A frame between two keyframes, half a second from each, finds one of them first.
    for i in (35, 95):
        bow = voc.transform(extractor.detect_distinct(seq.frame(i).image)[0].descriptors)[0]
        assert db.query(bow, n=1)[0][0] in (i - 5, i + 5)
