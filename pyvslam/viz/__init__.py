"""The rerun viewer: a run streamed live (``run --viz``/``--rrd``) or replayed (``view``).

Only :mod:`pyvslam.viz.rerun_log` imports rerun (the ``viz`` extra); importing this package
does not.
"""
