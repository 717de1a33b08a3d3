"""Where the runs of an ablation execute: in this process, in worker processes, or on Ray.

An executor takes job payloads (plain dicts, so they pickle anywhere) and a function that turns
one payload into an outcome dict, and yields ``(payload, outcome)`` as runs finish, in any order.
The function never raises for a failed run (it returns a ``"failed"`` outcome); an executor turns
what the function cannot report itself (a worker process that died, a lost Ray task) into a
``"failed"`` outcome too, so one bad run never stops the others. A Ctrl-C is not a failure: it
propagates, and the runs it interrupted are repeated on resume.

A worker process or a Ray task has one CPU, so its run keeps to one thread: the executor gives
each of its payloads ``"threads": 1``, and :func:`pyvslam.ablation.runner.execute_job` then runs
with :data:`ONE_THREAD_CONFIG` and :func:`limit_threads`. Runs in this process keep their own
configuration.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ..errors import ConfigError

log = logging.getLogger(__name__)

Payload = dict[str, Any]
JobFn = Callable[[Payload], dict[str, Any]]
EXECUTORS = ("process", "serial", "ray")
STOP_GRACE_S = 3.0  # seconds a stopped worker gets to write its partial run
RAY_RETRIES = 2  # Ray re-runs a task whose worker died; after that it is a failed run
# Read once when numpy's BLAS, OpenMP and numba load, so they are set before a worker starts.
ONE_THREAD_ENV = {name: "1" for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}
# The front end's two worker threads and the BA helper process stay off: the run is then the
# plain loop, which gives the same trajectory bit for bit (tested in test_vo_pipeline and
# test_ba_helper). The YOLO filter's onnxruntime session gets one intra-op thread.
ONE_THREAD_CONFIG = {"features.frontend_thread": False, "backend.helper_process": False}
ONE_THREAD_FILTER_ARGS = {"yolo": {"threads": "1"}}


def crash_outcome(payload: Payload, error: BaseException | str) -> dict[str, Any]:
    """The outcome of a run whose worker could not report one itself."""
    text = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
    return {"status": "failed", "error": text, "sequence": payload["sequence"],
            "filter": payload["label"], "run": payload["run"], "seed": payload["seed"]}


def limit_threads(threads: int) -> dict[str, Any]:
    """Keep OpenCV and numba in this process to ``threads`` threads.

    Returns:
        What the run gets, read back from the libraries and the environment: ``cv2_threads``,
        ``numba_threads`` and the :data:`ONE_THREAD_ENV` variables.
    """
    import cv2
    import numba

    cv2.setNumThreads(threads)
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    return {"cv2_threads": cv2.getNumThreads(), "numba_threads": numba.get_num_threads(),
            **{name: os.environ.get(name) for name in ONE_THREAD_ENV}}


def _one_thread(payloads: list[Payload]) -> list[Payload]:
    return [{**p, "threads": 1} for p in payloads]


@contextlib.contextmanager
def _one_thread_env() -> Iterator[None]:
    """:data:`ONE_THREAD_ENV` for the workers started inside; this process's own values after."""
    saved = {name: os.environ.get(name) for name in ONE_THREAD_ENV}
    os.environ.update(ONE_THREAD_ENV)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def run_serial(payloads: list[Payload], fn: JobFn) -> Iterator[tuple[Payload, dict[str, Any]]]:
    """Each run in this process, one after the other (for debugging and tests)."""
    for payload in payloads:
        yield payload, fn(payload)


def run_processes(payloads: list[Payload], fn: JobFn, jobs: int
                  ) -> Iterator[tuple[Payload, dict[str, Any]]]:
    """Runs in ``jobs`` spawned worker processes; a worker that dies fails only its own run.

    A broken pool cannot say which run killed it, so the runs it took down are each run again
    alone in a fresh worker: there, a death is certainly the run's own, and it is recorded.

    Args:
        payloads: the runs.
        fn: a picklable (module-level) function; it is imported again in each worker.
        jobs: number of worker processes.
    """
    broken: list[Payload] = []
    with _one_thread_env():  # the workers start as the pool hands out runs
        yield from _pool_round(_one_thread(payloads), fn, jobs, broken)
        for payload in broken:
            alone: list[Payload] = []
            yield from _pool_round([payload], fn, 1, alone)
            if alone:
                yield payload, crash_outcome(payload, "the worker process died during this run")


def _pool_round(payloads: list[Payload], fn: JobFn, jobs: int, broken: list[Payload]
                ) -> Iterator[tuple[Payload, dict[str, Any]]]:
    """One pool over ``payloads``; runs lost to a broken pool are appended to ``broken``."""
    pool = ProcessPoolExecutor(max_workers=max(1, jobs),
                               mp_context=multiprocessing.get_context("spawn"))
    try:
        futures: dict[Future, Payload] = {pool.submit(fn, p): p for p in payloads}
        while futures:
            done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for fut in done:
                payload = futures.pop(fut)
                try:
                    outcome = fut.result()
                except BrokenProcessPool:
                    broken.append(payload)
                    continue
                except Exception as exc:  # e.g. an outcome that would not pickle
                    outcome = crash_outcome(payload, exc)
                yield payload, outcome
    except BaseException:
        # Ctrl-C or SIGTERM: stop the running workers too, or they would take queued runs.
        procs = list((getattr(pool, "_processes", None) or {}).values())  # no public handle
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()  # SIGTERM: pyvslam.run saves the run as partial and stops
        for proc in procs:
            # A worker whose run ended takes the next queued run: give it time to save, then end it.
            proc.join(timeout=STOP_GRACE_S)
            if proc.is_alive():
                proc.kill()
        raise
    pool.shutdown(wait=True)


def _call(fn: JobFn, payload: Payload) -> dict[str, Any]:
    """A plain function for Ray to wrap (it refuses ``functools.partial`` objects)."""
    return fn(payload)


def run_ray(payloads: list[Payload], fn: JobFn, jobs: int, address: str | None
            ) -> Iterator[tuple[Payload, dict[str, Any]]]:
    """Runs as Ray tasks, one CPU each, on a local instance or the cluster at ``address``.

    The tasks write their run folders themselves, so on a cluster the ablation folder must be
    on a file system every node sees (the same path everywhere).
    """
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--executor ray needs Ray, which is not installed; "
            "install the extra: pip install 'pyvslam[distributed]'"
        ) from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address is None:
            kwargs["num_cpus"] = max(1, jobs)
        ray.init(address=address, **kwargs)
    refs: dict[Any, Payload] = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES,
                            runtime_env={"env_vars": ONE_THREAD_ENV})(_call)
        refs = {remote.remote(fn, p): p for p in _one_thread(payloads)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                payload = refs.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as exc:  # ray.exceptions.RayError and subclasses
                    outcome = crash_outcome(payload, exc)
                yield payload, outcome
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def execute(payloads: list[Payload], fn: JobFn, executor: str = "process", jobs: int = 1,
            address: str | None = None) -> Iterator[tuple[Payload, dict[str, Any]]]:
    """Dispatch to the executor named ``executor`` (``process``, ``serial`` or ``ray``).

    ``process`` with ``jobs == 1`` runs in this process: no worker start-up for one lane.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {executor!r}; use one of {', '.join(EXECUTORS)}")
    if jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {jobs}")
    if address is not None and executor != "ray":
        raise ConfigError("--address is for --executor ray only")
    if not payloads:
        return iter(())
    if executor == "ray":
        return run_ray(payloads, fn, jobs, address)
    if executor == "serial" or jobs == 1:
        return run_serial(payloads, fn)
    return run_processes(payloads, fn, jobs)
