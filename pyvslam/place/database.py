"""Keyframe database: an inverted file over bag-of-words vectors, and the candidate logic of
loop closing and relocalization (DBoW2; Mur-Artal and Tardos, ORB-SLAM, 2015/2017).

The inverted file lists, per word, the keyframes whose vector holds it and with what weight, so
a query touches only keyframes that share a word with it. On top of the ranked query sit the
three filters ORB-SLAM puts between "similar image" and "loop":

1. *Normalized score.* A candidate must score at least as high as the query's worst covisible
   neighbour does (:func:`min_neighbour_score`): what looks the same as a neighbour viewing
   the same scene is similar; anything lower is not.
2. *Groups.* A candidate's score is accumulated over its covisible group, and only groups above
   ``group_ratio`` of the best group survive (:func:`loop_candidates`,
   :func:`relocalization_candidates`): a true revisit is seen by several keyframes at once.
3. *Consistency.* A loop is accepted only when candidate groups of consecutive query keyframes
   overlap (:func:`check_consistency`).

The covisibility graph is not imported: functions take ``neighbours``, a dict or a callable
mapping a keyframe id to its ``[(neighbour id, weight), ...]`` (weight = shared map points).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

from .vocabulary import BowVector, score_l1

log = logging.getLogger(__name__)

Neighbours = (
    Mapping[int, Sequence[tuple[int, float]]] | Callable[[int], Sequence[tuple[int, float]]]
)


def neighbours_of(neighbours: Neighbours, keyframe_id: int, n: int | None = None) -> list[int]:
    """The ids of a keyframe's covisible neighbours, strongest first (ties: smaller id first).

    Args:
        neighbours: dict or callable, keyframe id -> [(neighbour id, weight)].
        keyframe_id: whose neighbours.
        n: at most this many (None: all).
    """
    if callable(neighbours):
        pairs = neighbours(keyframe_id)
    else:
        pairs = neighbours.get(keyframe_id, ())
    ranked = sorted(pairs, key=lambda p: (-p[1], p[0]))
    ids = [int(i) for i, _ in ranked if int(i) != keyframe_id]
    return ids if n is None else ids[:n]


class KeyframeDatabase:
    """Bag-of-words vectors of keyframes, indexed by word (the inverted file).

    Ids are the caller's (the map's keyframe ids); a removed id may be added again.
    """

    def __init__(self) -> None:
        self._inverted: dict[int, dict[int, float]] = defaultdict(dict)
        self._vectors: dict[int, BowVector] = {}

    def __len__(self) -> int:
        return len(self._vectors)

    def __contains__(self, keyframe_id: int) -> bool:
        return keyframe_id in self._vectors

    def bow(self, keyframe_id: int) -> BowVector:
        """The vector stored for a keyframe (KeyError when absent)."""
        return self._vectors[keyframe_id]

    def add(self, keyframe_id: int, bow: BowVector) -> None:
        """Index a keyframe's vector; an id already present is replaced."""
        if keyframe_id in self._vectors:
            self.remove(keyframe_id)
        self._vectors[keyframe_id] = bow
        for word, weight in zip(bow.word_ids.tolist(), bow.weights.tolist(), strict=True):
            self._inverted[word][keyframe_id] = weight

    def remove(self, keyframe_id: int) -> None:
        """Forget a keyframe (culled from the map); an unknown id is ignored."""
        bow = self._vectors.pop(keyframe_id, None)
        if bow is None:
            return
        for word in bow.word_ids.tolist():
            entries = self._inverted[word]
            entries.pop(keyframe_id, None)
            if not entries:
                del self._inverted[word]

    def common_words(self, bow: BowVector, exclude: Iterable[int] = ()) -> dict[int, int]:
        """How many words each indexed keyframe shares with ``bow`` (only those sharing one)."""
        skip = set(exclude)
        counts: dict[int, int] = defaultdict(int)
        for word in bow.word_ids.tolist():
            for kf in self._inverted.get(word, {}):
                if kf not in skip:
                    counts[kf] += 1
        return dict(counts)

    def query(
        self, bow: BowVector, n: int = 10, exclude: Iterable[int] = ()
    ) -> list[tuple[int, float]]:
        """The ``n`` keyframes scoring highest against ``bow`` (L1 score), best first.

        Computed from the inverted file: per common word the L1 score gains
        ``0.5 * (q + w - |q - w|)`` for unit-L1 vectors. Ties go to the smaller id.

        Returns:
            [(keyframe id, score in [0, 1])], at most ``n``, keyframes sharing no word left out.
        """
        skip = set(exclude)
        total = bow.weights.sum()
        if total <= 0:
            return []
        acc: dict[int, float] = defaultdict(float)
        for word, q in zip(bow.word_ids.tolist(), (bow.weights / total).tolist(), strict=True):
            for kf, w in self._inverted.get(word, {}).items():
                if kf not in skip:
                    acc[kf] += q + w - abs(q - w)
        ranked = sorted(acc.items(), key=lambda item: (-item[1], item[0]))
        return [(kf, 0.5 * s) for kf, s in ranked[:n]]


def min_neighbour_score(
    db: KeyframeDatabase, bow: BowVector, neighbour_ids: Iterable[int]
) -> float:
    """The lowest L1 score between ``bow`` and the indexed neighbours (1.0 with none indexed).

    ORB-SLAM's reference for a loop: a candidate must look at least this similar to the query.
    """
    scores = [score_l1(bow, db.bow(kf)) for kf in neighbour_ids if kf in db]
    return min(scores) if scores else 1.0


def loop_candidates(
    db: KeyframeDatabase,
    keyframe_id: int,
    bow: BowVector,
    neighbours: Neighbours,
    *,
    min_score: float | None = None,
    n_covisible: int = 10,
    min_common_ratio: float = 0.8,
    group_ratio: float = 0.75,
) -> list[tuple[int, float]]:
    """Loop candidates of a keyframe, as ORB-SLAM's ``DetectLoopCandidates``.

    Keyframes covisible with the query (and the query) are never candidates. Of the others,
    those sharing more than ``min_common_ratio`` of the most shared words are scored; those
    scoring at least ``min_score`` seed a group with their ``n_covisible`` best neighbours,
    whose scores are summed; groups above ``group_ratio`` of the best sum give their
    best-scoring keyframe.

    Args:
        db: the database (the query keyframe may be in it).
        keyframe_id: the query keyframe; bow: its vector.
        neighbours: covisibility, keyframe id -> [(neighbour id, weight)].
        min_score: default :func:`min_neighbour_score` over the query's neighbours.
    Returns:
        [(keyframe id, group score)], best group first (empty: no candidate).
    """
    connected = neighbours_of(neighbours, keyframe_id)
    if min_score is None:
        min_score = min_neighbour_score(db, bow, connected)
    exclude = {keyframe_id, *connected}
    return _grouped_candidates(
        db, bow, neighbours, exclude, min_score, n_covisible, min_common_ratio, group_ratio
    )


def relocalization_candidates(
    db: KeyframeDatabase,
    bow: BowVector,
    neighbours: Neighbours,
    *,
    n_covisible: int = 10,
    min_common_ratio: float = 0.8,
    group_ratio: float = 0.75,
) -> list[tuple[int, float]]:
    """Keyframes a lost frame may relocalize against, as ORB-SLAM's
    ``DetectRelocalizationCandidates``: :func:`loop_candidates` without excluded keyframes and
    without a minimum score.

    Returns:
        [(keyframe id, group score)], best group first.
    """
    return _grouped_candidates(
        db, bow, neighbours, set(), 0.0, n_covisible, min_common_ratio, group_ratio
    )


def _grouped_candidates(
    db: KeyframeDatabase,
    bow: BowVector,
    neighbours: Neighbours,
    exclude: set[int],
    min_score: float,
    n_covisible: int,
    min_common_ratio: float,
    group_ratio: float,
) -> list[tuple[int, float]]:
    common = db.common_words(bow, exclude)
    if not common:
        return []
    min_common = min_common_ratio * max(common.values())
    # Every keyframe past the shared-words bar is scored: they all count towards group sums,
    # though only those past the minimum score seed a group.
    scores = {kf: score_l1(bow, db.bow(kf)) for kf, c in common.items() if c > min_common}
    seeds = sorted(kf for kf, s in scores.items() if s >= min_score)
    groups: dict[int, float] = {}
    for kf in seeds:
        members = [kf, *neighbours_of(neighbours, kf, n_covisible)]
        scored = [m for m in members if m in scores]
        best = max(scored, key=lambda m: (scores[m], -m))
        groups[best] = max(groups.get(best, 0.0), sum(scores[m] for m in scored))
    if not groups:
        return []
    keep = group_ratio * max(groups.values())
    ranked = sorted(groups.items(), key=lambda item: (-item[1], item[0]))
    return [(kf, s) for kf, s in ranked if s > keep]


@dataclass(frozen=True)
class ConsistentGroup:
    """A candidate group carried from one query keyframe to the next.

    Attributes:
        members: keyframe ids of the group (a candidate and its covisible neighbours).
        count: how many consecutive queries before this one had an overlapping group.
    """

    members: frozenset[int]
    count: int


def check_consistency(
    previous: Sequence[ConsistentGroup],
    candidates: Iterable[int],
    neighbours: Neighbours,
    threshold: int = 3,
) -> tuple[list[ConsistentGroup], list[int]]:
    """ORB-SLAM's temporal consistency of loop candidates over consecutive keyframes.

    Each candidate's group (itself and all its neighbours) is compared with the groups kept
    from the previous query: sharing a keyframe with one continues its run (count + 1), else
    it starts a run at 0. A candidate whose run reaches ``threshold`` is accepted, so with the
    default 3 a loop is accepted at the fourth query keyframe in a row that sees the place.

    Args:
        previous: the groups returned by the previous call ([] at the start).
        candidates: this query's candidate keyframe ids (as from :func:`loop_candidates`).
        neighbours: covisibility, keyframe id -> [(neighbour id, weight)].
        threshold: run length that accepts a candidate.
    Returns:
        (groups to pass to the next call, accepted candidate ids in input order).
    """
    current: list[ConsistentGroup] = []
    extended = [False] * len(previous)
    accepted: list[int] = []
    for kf in candidates:
        group = frozenset([kf, *neighbours_of(neighbours, kf)])
        consistent_somewhere = False
        for i, old in enumerate(previous):
            if group.isdisjoint(old.members):
                continue
            consistent_somewhere = True
            count = old.count + 1
            if not extended[i]:  # a previous group continues into one current group only
                current.append(ConsistentGroup(group, count))
                extended[i] = True
            if count >= threshold and kf not in accepted:
                accepted.append(kf)
        if not consistent_somewhere:
            current.append(ConsistentGroup(group, 0))
    return current, accepted
