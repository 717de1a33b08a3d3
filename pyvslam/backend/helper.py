"""Bundle adjustment in a helper process, so that the front end and the tracking keep working.

gtsam's Python bindings hold the GIL while they optimize (about 100 ms per keyframe window at
640x480), and with it they stop every other thread of the process: the one that reads and
detects the next frames (:func:`~pyvslam.odometry.prepared_frames`), and the tracking. Sent to
a helper process, the same optimization leaves the GIL free.

The odometry uses it in two ways (``backend.deferred_s``). By default it hands a keyframe's
window over (:meth:`BundleAdjustHelper.submit`) and goes on tracking; the result is collected
(:meth:`BundleAdjustHelper.collect`) and written into the map at a fixed later frame, so the
optimization overlaps the tracking of the next frames. With ``deferred_s = 0`` it waits for the
result at once (:meth:`BundleAdjustHelper.solve`), and only the front-end thread gains.

Either way the helper runs the same function on the same arrays (they travel pickled, bit for
bit) and the result lands at the same point of the pipeline, so the trajectory is the one an
in-process optimization gives, bit for bit (tested). When the helper is not ready yet (it starts
in the background, about 0.3 s) or has died, the window is optimized in this process instead,
with the same result.

One helper serves every odometry of the process, one window at a time. It is a plain
``python -m pyvslam.backend.helper`` child (no multiprocessing bootstrapping, so a user's script
is never imported a second time), talking over a socket pair; it ignores Ctrl-C (the parent
handles it) and exits when the parent closes the socket or dies.
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from ..errors import BackendError

log = logging.getLogger(__name__)


class BundleAdjustHelper:
    """The parent's handle on the helper process (use :func:`shared_helper`).

    Windows go in with :meth:`submit` and their results come back with :meth:`collect`, so
    the caller can go on between the two (``backend.deferred_s``); :meth:`solve` does both.
    The helper answers in the order it was asked; answers for other tickets that arrive while
    one is awaited are kept until collected.
    """

    def __init__(self) -> None:
        self._pid = os.getpid()  # the process this handle belongs to (see _adopt)
        self._lock = threading.Lock()
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._ready = False
        self._next_ticket = 0
        self._asked: set[int] = set()  # tickets sent, not answered yet
        self._answers: dict[int, Any] = {}  # answered, not collected yet
        self.failed = False  # the helper could not start or died: windows stay in-process
        self.restarts = 0  # helpers started again after one died (at most MAX_RESTARTS)
        self.users = 0  # odometries using it (acquire/release)
        self.cpu_seconds = 0.0  # CPU time the helper spent optimizing, summed over windows
        self.windows = 0  # windows the helper optimized

    def acquire(self) -> None:
        """One more user (an odometry's local mapper); see :meth:`release`."""
        self.users += 1

    def release(self) -> None:
        """One user fewer; the process stops with the last (a later window starts it again)."""
        self.users = max(self.users - 1, 0)
        if self.users == 0:
            self.close()

    def start(self) -> None:
        """Start the helper in the background (returns at once; idempotent)."""
        self._adopt()
        with self._lock:
            self._start()

    def _adopt(self) -> None:
        """After a fork, let go of the parent's helper (its socket is the parent's to use) and
        start afresh in this process; windows the parent had sent are optimized here."""
        if self._pid == os.getpid():
            return
        self._pid, self._lock = os.getpid(), threading.Lock()  # the lock may have been held
        if self._conn is not None:
            self._conn.close()  # this process's copy of the descriptor only
        self._proc, self._conn, self._ready = None, None, False
        self._asked, self._answers = set(), {}

    def _start(self) -> None:
        if self._proc is not None:
            return
        if self.failed:  # it died: a fresh one, a few times in a process's life
            if self.restarts >= MAX_RESTARTS:
                return
            self.restarts += 1
            self.failed = False
        parent_end, child_end = socket.socketpair()
        # The child imports this very package, wherever it came from (an install, a checkout):
        # its folder goes first on the child's own sys.path; the environment stays as it is.
        package_root = str(Path(__file__).resolve().parents[2])
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _BOOT, package_root, str(child_end.fileno())],
                pass_fds=(child_end.fileno(),),
                stdin=subprocess.DEVNULL,
                env=env,
            )
        except (OSError, ValueError) as exc:  # ValueError: no pass_fds (Windows)
            log.warning("no bundle-adjustment helper process (%s): BA runs in-process", exc)
            self.failed = True
            self.restarts = MAX_RESTARTS  # it cannot start here: no point in trying again
            parent_end.close()
            return
        finally:
            child_end.close()
        self._conn = Connection(parent_end.detach())

    def submit(self, problem: Any, **options: Any) -> int | None:
        """Send ``bundle_adjust(problem, **options)`` to the helper; a ticket, or None when it
        cannot take it (not ready yet, or dead): the caller then optimizes in-process."""
        self._adopt()
        with self._lock:
            self._start()  # again after an interrupt stopped it; nothing when it failed
            if self._conn is None or self.failed or not self._is_ready():
                return None
            ticket = self._next_ticket
            try:
                self._conn.send((ticket, problem, options))
            except OSError as exc:
                self._died(exc)
                return None
            self._next_ticket += 1
            self._asked.add(ticket)
            return ticket

    def collect(self, ticket: int | None, timeout_s: float | None = None) -> Any | None:
        """The result of a submitted window (waits for it), or None when the helper failed.

        An interrupt while waiting stops the helper (its answers would come late) and is
        re-raised; the next window starts a fresh helper.

        Args:
            ticket: what :meth:`submit` returned (None: nothing to collect).
            timeout_s: the longest wait, seconds (None: no limit).

        Raises:
            BackendError: no answer within ``timeout_s`` (a hung optimizer); the helper is
                stopped, and the next window starts a fresh one.
        """
        self._adopt()
        if ticket is None:
            return None
        with self._lock:
            try:
                while ticket not in self._answers and ticket in self._asked:
                    if timeout_s is not None and not self._conn.poll(timeout_s):
                        pid = self._proc.pid if self._proc is not None else None
                        self._stop(failed=True)
                        raise BackendError(
                            f"the bundle-adjustment helper process (pid {pid}) gave no answer "
                            f"within {timeout_s:g} s (backend.helper_timeout_s); it was stopped"
                        )
                    answer_to, *answer = self._conn.recv()
                    self._asked.discard(answer_to)
                    self._answers[answer_to] = answer
            except (EOFError, OSError) as exc:
                self._died(exc)
            except BackendError:
                raise
            except BaseException:
                self._stop(failed=False)
                raise
            if ticket not in self._answers:
                return None
            status, value, cpu, records = self._answers.pop(ticket)
        self.cpu_seconds += cpu
        self.windows += 1
        for name, level, message in records:  # the helper's log lines, as if logged here
            logging.getLogger(name).log(level, "%s", message)
        if status != "ok":
            log.warning("bundle adjustment failed in the helper (%s): BA runs in-process", value)
            return None
        return value

    def solve(self, problem: Any, timeout_s: float | None = None, **options: Any) -> Any | None:
        """``bundle_adjust(problem, **options)`` computed by the helper, or None when it cannot
        (the caller then optimizes in-process); ``timeout_s`` as in :meth:`collect`."""
        return self.collect(self.submit(problem, **options), timeout_s)

    def _died(self, exc: BaseException) -> None:
        log.warning("bundle-adjustment helper died (%s): BA runs in-process", exc)
        self._stop(failed=True)

    def wait_ready(self, timeout: float = 10.0) -> bool:
        """Wait until the helper can take windows (for tests and benchmarks); whether it can."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if self.failed or self._conn is None or self._is_ready():
                    return self._ready
            time.sleep(0.01)
        return False

    def _is_ready(self) -> bool:
        """Whether the helper has said it is ready (it sends one message once its imports are
        done); never waits."""
        if not self._ready and self._conn is not None and self._conn.poll(0):
            try:
                self._ready = self._conn.recv() == "ready"
            except (EOFError, OSError):
                self._stop(failed=True)
        return self._ready

    def _stop(self, failed: bool) -> None:
        if self._conn is not None:
            self._conn.close()
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
        self._proc, self._conn, self._ready = None, None, False
        self._asked.clear()
        self.failed = self.failed or failed

    def close(self) -> None:
        """Stop the helper (it exits when its socket closes)."""
        self._adopt()
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
            if self._proc is not None:
                try:
                    self._proc.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
                self._proc = None
            self._ready = False


MAX_RESTARTS = 3  # fresh helpers after one died, per process

# The child's first line: this package's folder on its own sys.path, then the serving loop.
# Ctrl-C is ignored first of all: a terminal's reaches the helper too, and one arriving while
# it imports numpy and gtsam (most of a second) would otherwise end it there.
_BOOT = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "import sys; sys.path.insert(0, sys.argv[1]); "
    "from pyvslam.backend.helper import _serve; _serve(int(sys.argv[2]))"
)

_shared: dict[str, BundleAdjustHelper] = {}
_shared_lock = threading.Lock()


def _after_fork_in_child() -> None:
    global _shared_lock
    _shared_lock = threading.Lock()  # it may have been held by another thread at the fork


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def helper_pays(config: Any) -> bool:
    """Whether optimizing in a helper process pays for a run with ``config`` (a VOConfig): only
    while a front-end thread would otherwise wait for gtsam, which holds the GIL
    (``backend.helper_process`` and ``features.frontend_thread``)."""
    return bool(config.backend.helper_process and config.features.frontend_thread)


def shared_helper(name: str = "window") -> BundleAdjustHelper:
    """The process's helper called ``name``, started on first use and stopped at exit: the
    local windows go to ``"window"``, a loop's global bundle adjustment to ``"global"`` (a
    second process, so that the windows never wait behind it)."""
    with _shared_lock:
        if name not in _shared:
            _shared[name] = BundleAdjustHelper()
            atexit.register(_shared[name].close)
        _shared[name].start()
        return _shared[name]


class _Collect(logging.Handler):
    """Keeps the helper's log records, to be sent back and logged by the parent."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[tuple[str, int, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append((record.name, record.levelno, record.getMessage()))


def _serve(fd: int) -> None:
    """The helper's loop: (problem, options) in, (status, result, cpu s, log records) out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    conn = Connection(fd)
    from .bundle_adjustment import bundle_adjust
    from .bundle_adjustment import log as ba_log

    collect = _Collect()
    ba_log.addHandler(collect)
    ba_log.setLevel(logging.DEBUG)  # the parent's own level decides what is shown
    ba_log.propagate = False
    try:
        conn.send("ready")
    except OSError:  # the parent is gone already
        return
    while True:
        try:
            ticket, problem, options = conn.recv()
        except (EOFError, OSError):  # the parent closed the socket or died
            return
        start = time.process_time()
        try:
            reply = ("ok", bundle_adjust(problem, **options))
        except Exception as exc:  # noqa: BLE001 (reported to the parent, which optimizes here)
            reply = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send((ticket, *reply, time.process_time() - start, collect.records))
        except OSError:  # the parent is gone
            return
        collect.records = []


if __name__ == "__main__":
    _serve(int(sys.argv[1]))
