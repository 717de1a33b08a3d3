"""Interruptions of real runs: SIGINT / SIGTERM, a second run on the same folder, a full disk.

The runs are real processes (``python -m pyvslam ...``) over the demo clip. The VO's speed on a
busy machine is unknown, so no test sleeps a fixed time: each waits until the run's progress bar
shows frames being processed (or until a run's files appear), then acts.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from pyvslam import cli
from pyvslam import io as pio
from pyvslam.ablation import ablate, plan_from_options

WAIT_S = 180  # generous: the machine may be shared by several test runs
FAST = ["--set", "features.n_features=800"]


def start(args: list[str], log: Path, cwd: Path) -> subprocess.Popen:
    """``python -m pyvslam ARGS`` with stdout and stderr into ``log``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with open(log, "wb") as handle:
        return subprocess.Popen(
            [sys.executable, "-m", "pyvslam", *args],
            stdout=handle,
            stderr=subprocess.STDOUT,
            cwd=cwd,
            env=env,
        )


def wait_for(condition, proc: subprocess.Popen, what: str) -> None:
    """Poll ``condition()`` until true; fail if the process ends first or WAIT_S pass."""
    deadline = time.monotonic() + WAIT_S
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit {proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def frames_shown(log: Path) -> int:
    """The largest frame count the run's progress bar has printed so far."""
    text = log.read_bytes().decode("utf-8", errors="replace")
    counts = [int(n) for n in re.findall(r"(\d+)/\d+ \[", text)]
    return max(counts, default=0)


def finish(proc: subprocess.Popen) -> int:
    try:
        return proc.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("the run did not stop after the signal")


def assert_valid_partial(out: Path) -> dict:
    """run.json says partial and agrees with trajectory.tum; nothing half-written is left."""
    record = json.loads((out / "run.json").read_text())
    assert record["partial"] is True
    assert 2 <= record["frames_processed"] < record["frames_total"]
    assert [f["index"] for f in record["frames"]] == list(range(record["frames_processed"]))
    traj = pio.read_tum(out / "trajectory.tum")
    assert len(traj) == record["frames_posed"]
    assert len(pio.read_tum(out / "keyframes.tum")) >= 0
    assert not list(out.glob(".*.tmp")), "a temporary file was left behind"
    assert not (out / ".lock").exists(), "the lock must be released on interrupt"
    return record


def test_sigint_leaves_a_valid_partial_run(tmp_path):
    out, log = tmp_path / "out", tmp_path / "log.txt"
    # the whole demo clip with the default features: seconds of work, so the run is still going
    # when the signals come (with FAST a fast machine finishes 60 frames in one second)
    proc = start(["run", "--out", str(out)], log, tmp_path)
    wait_for(lambda: frames_shown(log) >= 2, proc, "two frames were processed")
    helpers = _helper_children(proc.pid)
    for helper in helpers or []:  # a terminal's Ctrl-C reaches the helpers too: they ignore
        # it from their first line on, once the interpreter has started (on a busy machine
        # that takes a while): the kernel's mask of ignored signals says when
        wait_for(lambda h=helper: _ignores_sigint(h), proc, "the helper ignored SIGINT")
        os.kill(helper, signal.SIGINT)
    time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it was interrupted"
    assert all(Path(f"/proc/{h}").exists() for h in helpers or [])
    proc.send_signal(signal.SIGINT)
    assert finish(proc) == 130
    assert_valid_partial(out)
    assert "interrupted" in log.read_text(errors="replace")
    if helpers is None:
        return  # no /proc children list here
    # at most the two (the local windows' and a loop's global adjustment's, started with the
    # run or its first window); any that was started goes with its run
    assert len(helpers) <= 2
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{h}").exists() for h in helpers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(Path(f"/proc/{h}").exists() for h in helpers), "the helper outlived its run"


def _ignores_sigint(pid: int) -> bool:
    """Whether process ``pid`` ignores SIGINT (``SigIgn`` in Linux's /proc status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigIgn:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGINT - 1) & 1)
    return False


def _helper_children(pid: int) -> list[int] | None:
    """Pids of the BA helper processes started by process ``pid`` (None without Linux's
    /proc children list)."""
    listing = Path(f"/proc/{pid}/task/{pid}/children")
    if not listing.exists():
        return None
    children = listing.read_text().split()
    out = []
    for child in children:
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
        if any(b"pyvslam.backend.helper" in part for part in cmdline):
            out.append(int(child))
    return out


def test_second_run_on_the_same_folder_is_refused_then_sigterm(tmp_path):
    out = tmp_path / "out"
    # the whole demo clip with the default features, still going when the refused run is done
    first = start(["run", "--out", str(out)], tmp_path / "a.txt", tmp_path)
    wait_for(lambda: frames_shown(tmp_path / "a.txt") >= 2, first, "two frames were processed")
    second = subprocess.run(
        [sys.executable, "-m", "pyvslam", "run", "--max-frames", "5", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=WAIT_S,
        check=False,
    )
    assert second.returncode == 1
    error_lines = [line for line in second.stderr.splitlines() if line.startswith("error:")]
    assert len(error_lines) == 1 and f"in use by another run (pid {first.pid})" in error_lines[0]
    assert first.poll() is None, "the first run must be untouched by the refused one"
    first.send_signal(signal.SIGTERM)
    assert finish(first) == 130
    record = assert_valid_partial(out)
    assert record["seed"] == 0 and record["frames_total"] == 100  # the first run's own record


def test_sigint_during_ablate_keeps_finished_runs(tmp_path):
    out, log = tmp_path / "abl", tmp_path / "log.txt"
    # Runs long enough (40 frames, past the initialization) that the signal lands mid-run rather
    # than after the last one, when the process may already be shutting down.
    args = [
        "ablate",
        "--seq",
        "demo",
        "--filters",
        "none",
        "--runs",
        "2",
        "--max-frames",
        "40",
        "--out",
        str(out),
        "--executor",
        "serial",
        "--no-progress",
    ]
    proc = start(args, log, tmp_path)
    run0 = out / "runs" / "demo" / "none" / "run00"
    run1 = run0.parent / "run01"
    wait_for(
        lambda: (run0 / "outcome.json").exists() and (run1 / ".lock").exists(),
        proc,
        "the second run started",
    )
    time.sleep(0.5)  # let it get past its set-up into the frames
    proc.send_signal(signal.SIGINT)
    assert finish(proc) == 130
    assert json.loads((run0 / "outcome.json").read_text())["status"] == "ok"
    assert not (run1 / "outcome.json").exists(), "an interrupted run must not look finished"
    record = json.loads((run1 / "run.json").read_text())
    assert record["partial"] is True
    assert len(pio.read_tum(run1 / "trajectory.tum")) == record["frames_posed"]
    assert not (out / ".lock").exists() and not (run1 / ".lock").exists()
    # A resume would run exactly the interrupted run: the finished one is kept as it was.
    plan = plan_from_options(sequences=["demo"], filters=["none"], runs=2, max_frames=40)
    outcomes = ablate(plan, out, run_nothing=True, report=False).outcomes
    assert outcomes[0]["status"] == "ok" and outcomes[1] is None


DiskUsage = namedtuple("DiskUsage", "total used free")


@pytest.mark.parametrize("problem", ["full", "unwritable", "below_a_file"])
def test_unusable_output_folder_fails_before_any_frame(tmp_path, monkeypatch, capsys, problem):
    import pyvslam.odometry
    import pyvslam.results

    def no_frames(*args, **kwargs):
        raise AssertionError("a frame was processed although the output folder is unusable")

    monkeypatch.setattr(pyvslam.odometry.VisualOdometry, "process", no_frames)
    out = tmp_path / "out"
    if problem == "full":
        monkeypatch.setattr(
            pyvslam.results.shutil, "disk_usage", lambda path: DiskUsage(10**9, 10**9 - 4096, 4096)
        )
    elif problem == "unwritable":  # root may write anywhere, so the check itself is simulated
        monkeypatch.setattr(pyvslam.results.os, "access", lambda path, mode: False)
    else:
        (tmp_path / "afile").write_text("x")
        out = tmp_path / "afile" / "out"
    code = cli.main(["run", "--no-progress", "--max-frames", "3", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err.count("\n") == 0 and err.startswith("error:")
    words = {"full": "KiB free", "unwritable": "not writable", "below_a_file": "cannot create"}
    assert words[problem] in err and str(out) in err
    assert not out.exists() or sorted(os.listdir(out)) == []


WRITER = """
import sys
import numpy as np
from pyvslam import io
from pyvslam.types import Trajectory
n, path = int(sys.argv[1]), sys.argv[2]
T = np.tile(np.eye(4), (n, 1, 1))
for version in range(1, 10**6):
    T[:, 0, 3] = version
    io.write_tum(path, Trajectory(np.arange(n, dtype=np.float64), T))
    print(version, flush=True)
"""


def test_sigkill_mid_write_never_leaves_a_truncated_trajectory(tmp_path):
    """Killed (SIGKILL, no clean-up) while rewriting a file: the file is an old or a new
    version, whole; never a truncated one that would read as a shorter trajectory."""
    n, path, log = 20_000, tmp_path / "trajectory.tum", tmp_path / "versions.txt"
    with open(log, "wb") as handle:
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(n), str(path)], stdout=handle)
    wait_for(lambda: len(log.read_bytes().split()) >= 2, proc, "two versions were written")
    proc.send_signal(signal.SIGKILL)
    assert finish(proc) == -signal.SIGKILL
    traj = pio.read_tum(path)
    assert len(traj) == n
    version = traj.T_world_cam[0, 0, 3]
    assert version >= 2 and np.all(traj.T_world_cam[:, 0, 3] == version)


def test_disk_full_during_the_run_is_one_line_and_leaves_no_truncated_file(
    tmp_path, monkeypatch, capsys
):
    """The disk fills after the start-up checks: every write fails with ENOSPC."""
    import errno

    import pyvslam.io

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    out = tmp_path / "out"
    monkeypatch.setattr(pyvslam.io.os, "fsync", full)
    code = cli.main(["run", "--no-progress", "--max-frames", "2", "--out", str(out), *FAST])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("error: cannot write") and "No space left on device" in err[-1]
    assert not any("Traceback" in line for line in err), "a known error needs no traceback"
    assert sorted(os.listdir(out)) == [], "no file (not even a temporary one) may remain"


class _InterruptInsideCompiledCode:
    """On its 6th frame, fails the way a numba function does when Ctrl-C lands in a Python
    callback it made: a SystemError whose cause is the KeyboardInterrupt."""

    name = "interrupt_in_numba"

    def __init__(self):
        self.calls = 0

    def keep(self, image, points_xy, sizes):
        self.calls += 1
        if self.calls == 6:
            try:
                raise KeyboardInterrupt("signal 15")
            except KeyboardInterrupt as exc:
                raise SystemError("CPUDispatcher returned a result with an exception set") from exc
        return np.ones(len(points_xy), bool)


def test_interrupt_reported_as_another_error_still_ends_as_interrupted(tmp_path):
    import pyvslam
    from pyvslam.errors import interrupt_in_chain

    with pytest.raises(KeyboardInterrupt, match="signal 15"):
        pyvslam.run(
            None, filter=_InterruptInsideCompiledCode(), out=tmp_path / "out", max_frames=20
        )
    record = json.loads((tmp_path / "out" / "run.json").read_text())
    assert record["partial"] is True and record["frames_processed"] == 5
    try:
        raise ValueError("plain failure")
    except ValueError as exc:
        assert interrupt_in_chain(exc) is None


def test_an_interrupt_while_plotting_leaves_run_json_and_the_trajectory_in_agreement(
    tmp_path, monkeypatch
):
    """Drawing the plots is the slow last step: an interrupt there must not leave a stale
    run.json beside a newer trajectory (the plots are written after both)."""
    import pyvslam
    from pyvslam.evaluation import plots

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "save_plots", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        pyvslam.run(None, out=out, max_frames=20)
    record = json.loads((out / "run.json").read_text())
    traj = pio.read_tum(out / "trajectory.tum")
    assert record["frames_processed"] == 20
    assert record["frames_posed"] == len(traj) >= 10
    assert record["ate"] is not None and (out / "ate.json").exists()


def _checkpoints(tmp_path, monkeypatch, every_s: float, share: float) -> list[dict]:
    """run.json as each write of an 8-frame run of the demo clip left it, in order."""
    import pyvslam.api

    monkeypatch.setattr(pyvslam.api, "CHECKPOINT_S", every_s)
    monkeypatch.setattr(pyvslam.api, "CHECKPOINT_SHARE", share)
    written, write = [], pyvslam.api._RunState.write

    def recording_write(self, partial: bool, with_eval: bool) -> None:
        write(self, partial, with_eval)
        written.append(json.loads((self.folder.path / "run.json").read_text()))

    monkeypatch.setattr(pyvslam.api._RunState, "write", recording_write)
    out = tmp_path / "out"
    assert cli.main(["run", "--no-progress", "--max-frames", "8", "--out", str(out)]) == 0
    return written


def test_checkpoints_hold_the_frames_so_far(tmp_path, monkeypatch):
    """A checkpoint whenever the time allows (here: after every frame) is a partial run.json
    of the frames processed so far; the last write is the whole run."""
    written = _checkpoints(tmp_path, monkeypatch, every_s=0.0, share=1e9)
    assert [(r["partial"], r["frames_processed"]) for r in written] == [
        *((True, k) for k in range(1, 9)),
        (False, 8),
    ]
    assert all(len(r["frames"]) == r["frames_processed"] for r in written)
    assert [r["checkpoints"]["count"] for r in written] == [*range(8), 8]


def test_checkpoints_take_at_most_their_share_of_the_run(tmp_path, monkeypatch):
    """After a checkpoint that took t seconds the next waits t / share: with a share of 1e-9, the
    one after the first frame is the last before the end."""
    written = _checkpoints(tmp_path, monkeypatch, every_s=0.0, share=1e-9)
    assert [(r["partial"], r["frames_processed"]) for r in written] == [(True, 1), (False, 8)]


def test_a_run_shorter_than_the_interval_writes_its_files_once(tmp_path, monkeypatch):
    written = _checkpoints(tmp_path, monkeypatch, every_s=3600.0, share=0.05)
    assert [(r["partial"], r["frames_processed"]) for r in written] == [(False, 8)]
    assert written[0]["checkpoints"] == {"count": 0, "seconds": 0.0}
