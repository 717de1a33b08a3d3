"""Trajectory evaluation: ATE/RPE through evo (:mod:`.ate`), per map segment
(:mod:`.segments`) and pictures of it (:mod:`.plots`).

evo and matplotlib are imported only when a function that needs them runs.
"""

from .ate import ALIGNMENTS, AteResult, evaluate, evaluate_files
from .segments import SegmentAte, evaluate_segments, split_at_times

__all__ = [
    "ALIGNMENTS",
    "AteResult",
    "SegmentAte",
    "evaluate",
    "evaluate_files",
    "evaluate_segments",
    "split_at_times",
]
