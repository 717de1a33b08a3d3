"""A stand-in for ``pyvslam.run`` that writes the same files, for testing the ablation runner.

Module-level (not inside a test) so worker processes can import it. Its behaviour is chosen by
the filter: ``none`` and ``ggcm`` succeed with seeded errors (``ggcm`` 10 % lower), ``yolo``
fails like a missing model, ``keep_all:crash=1`` kills its worker process, and
``keep_all:interrupt=N`` raises KeyboardInterrupt on seed N (a Ctrl-C in the middle).
Every call is logged as one line (the run's folder) in ``<ablation folder>/calls.log``, and
``run.json`` says under ``"seen"`` what the run was given and which thread counts it ran with.
Named ``test_*`` to sit with the ablation tests; it holds no tests itself.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import cv2
import numba
import numpy as np

from pyvslam import io
from pyvslam.errors import ModelError
from pyvslam.evaluation import AteResult

N_FRAMES = 12


def fake_ate(sequence: str, filter: str, seed: int) -> AteResult:
    """Deterministic per-pose errors: a level per sequence, 10 % lower for ggcm, seed noise."""
    level = 1.0 if "06" in sequence else 0.5
    scale = 0.9 if filter == "ggcm" else 1.0
    rng = np.random.default_rng(seed)
    errors = level * scale * (1.0 + 0.2 * rng.random(N_FRAMES))
    t = np.arange(N_FRAMES, dtype=np.float64) * 0.1
    gt = np.stack([t, np.zeros_like(t), 2 * t], axis=1)
    est = gt + np.stack([errors, np.zeros_like(t), np.zeros_like(t)], axis=1)
    return AteResult(
        rmse=float(np.sqrt(np.mean(errors**2))), mean=float(errors.mean()),
        median=float(np.median(errors)), std=float(errors.std()), max=float(errors.max()),
        min=float(errors.min()), n_matched=N_FRAMES, scale=1.0, rpe_rmse=0.0, rpe_mean=0.0,
        errors=errors, timestamps=t, est_aligned=est, gt_positions=gt,
    )


def seen_by_the_run(config: dict | None, filter_args: dict) -> dict:
    """What a run was given and the thread counts of the process it ran in."""
    env = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
    return {"config": config, "filter_args": filter_args, "pid": os.getpid(),
            "cv2_threads": cv2.getNumThreads(), "numba_threads": numba.get_num_threads(),
            "env": {name: os.environ.get(name) for name in env}}


def fake_run(seq, *, data_root=None, filter="none", filter_args=None, config=None, seed=0,
             out=None, overwrite=False, max_frames=None, progress=False, **_):
    out = Path(out)
    log = out.parents[3] / "calls.log"
    with open(log, "a") as fh:
        fh.write(f"{out.relative_to(out.parents[3])}\n")
    args = filter_args or {}
    if filter == "yolo":
        raise ModelError("data/models/ggcm_yolo.onnx not found; train or download the model")
    if args.get("crash"):
        os._exit(3)
    if args.get("interrupt") and int(args["interrupt"]) == seed:
        raise KeyboardInterrupt
    ate = fake_ate(seq, filter, seed)
    n = max_frames or N_FRAMES
    counts = {"OK": n - 1, "LOST": seed % 2, "reinitializations": 0}
    io.write_json(out / "run.json", {
        "sequence": seq, "filter": filter, "seed": seed, "partial": False, "frames_total": n,
        "frames_processed": n, "frames_posed": n - 1, "seconds": 1.0, "fps": float(n),
        "counts": counts, "ate": ate.as_dict(), "frames": [], "seen": seen_by_the_run(config, args),
    })
    return SimpleNamespace(ate=ate, out_dir=out, counts=counts)
