"""Trajectory evaluation: ATE/RPE through evo (:mod:`.ate`) and pictures of it (:mod:`.plots`).

evo and matplotlib are imported only when a function that needs them runs.
"""

from .ate import ALIGNMENTS, AteResult, evaluate, evaluate_files

__all__ = ["ALIGNMENTS", "AteResult", "evaluate", "evaluate_files"]
