"""Ablations: filtered against unfiltered over many seeded runs, with paired statistics.

- :mod:`.plan`: the ``--filters`` grammar, jobs (one per sequence, filter and seed), presets.
- :mod:`.runner`: :func:`ablate`, resumable, one ``outcome.json`` per finished run.
- :mod:`.executors`: in-process, worker processes, or a Ray cluster.
- :mod:`.stats`, :mod:`.report`, :mod:`.plots`: medians over runs, Wilcoxon tests, tables, figures.
"""

from .plan import PRESETS, FilterSpec, Job, Plan, parse_filter, parse_filters, plan_from_options
from .report import write_report
from .runner import AblationResult, ablate, execute_job, load_outcome

__all__ = [
    "PRESETS", "AblationResult", "FilterSpec", "Job", "Plan", "ablate", "execute_job",
    "load_outcome", "parse_filter", "parse_filters", "plan_from_options", "write_report",
]
