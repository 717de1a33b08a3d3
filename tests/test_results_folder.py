"""The results folder: a second run is refused, a stale lock is taken over, bad folders fail early."""

import os
import subprocess
import sys

import pytest

from pyvslam.errors import OutputError
from pyvslam.results import claim


def test_second_claim_of_a_live_folder_is_refused(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (tmp_path / ".lock").write_text(str(holder.pid))
        with pytest.raises(OutputError, match=f"in use by another run \\(pid {holder.pid}\\)"):
            claim(tmp_path)
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_is_taken_over_and_released(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".lock").write_text(str(dead.pid))
    folder = claim(tmp_path)
    assert (tmp_path / ".lock").read_text() == str(os.getpid())
    folder.release()
    assert not (tmp_path / ".lock").exists()


def test_finished_run_needs_overwrite(tmp_path):
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(OutputError, match="already holds a run"):
        claim(tmp_path)
    assert not (tmp_path / ".lock").exists()
    claim(tmp_path, overwrite=True).release()


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into read-only folders")
def test_unwritable_folder_fails_before_work(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    with pytest.raises(OutputError, match="not writable"):
        claim(ro / "sub")


def test_folder_below_a_file_fails_before_work(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match="cannot create results folder"):
        claim(tmp_path / "afile" / "sub")
