"""The results folder of one run: where it goes, who holds it, and what is written into it.

File names are fixed so that scripts can rely on them:

- ``trajectory.tum``   every posed frame, the sequence's own timestamps
- ``trajectory.kitti`` the same poses as 3x4 rows (KITTI sequences only)
- ``keyframes.tum``    keyframe poses
- ``map.ply``          the map points
- ``run.json``         config, versions, seed, per-frame records, counts, ``"partial"``
- ``ate.json``, ``trajectory.png``, ``ate_over_time.png``  the evaluation, when ground truth exists

Every file is written atomically (temporary file, then rename), so a killed run never leaves a
truncated file that looks complete. A ``.lock`` file keeps a second run out of a folder in use.
"""

from __future__ import annotations

import datetime as _dt
import errno
import os
import platform
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import OutputError
from .io import make_writable_dir

LOCK_NAME = ".lock"
OUTPUT_NAMES = (
    "trajectory.tum",
    "trajectory.kitti",
    "keyframes.tum",
    "map.ply",
    "run.json",
    "ate.json",
    "trajectory.png",
    "ate_over_time.png",
)
# io.atomic_write writes ".<name>.<8 random characters>.tmp" first, then renames it
TEMP_EXTRA = len("." + ".12345678.tmp")
MIN_FREE_BYTES = 20 * 1024 * 1024  # a run writes a few MB at most; refuse when less is free


def default_out_dir(sequence_name: str, filter_name: str, base: Path | None = None) -> Path:
    """``results/<seq>/<filter>/<time>/`` under ``base`` (the working directory by default)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    safe = [re.sub(r"[^A-Za-z0-9_.=,-]+", "_", part) for part in (sequence_name, filter_name)]
    return (base or Path.cwd()) / "results" / safe[0] / safe[1] / stamp


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass
class OutputFolder:
    """A results folder held by this process until :meth:`release`.

    Use :func:`claim` to get one; it checks that the folder is writable, has some free space,
    is not held by another live run, and does not already hold a finished run.
    """

    path: Path
    lock: Path

    def file(self, name: str) -> Path:
        return self.path / name

    def release(self) -> None:
        try:
            self.lock.unlink()
        except FileNotFoundError:
            pass


def claim(path: Path, overwrite: bool = False) -> OutputFolder:
    """Create (if needed) and lock the results folder ``path``.

    Raises:
        OutputError: the folder cannot be created or written, the disk is nearly full,
            another live run holds it, or it already holds a finished run and not ``overwrite``.
    """
    path = Path(path)
    _check_names_fit(path)
    make_writable_dir(path, OutputError, "results folder")
    free = shutil.disk_usage(path).free
    if free < MIN_FREE_BYTES:
        raise OutputError(f"results folder {path} has only {free // 1024} KiB free")
    lock = path / LOCK_NAME
    _take_lock(lock)
    if (path / "run.json").exists() and not overwrite:
        lock.unlink()
        raise OutputError(
            f"results folder {path} already holds a run (run.json); "
            "choose another --out or pass --overwrite"
        )
    return OutputFolder(path=path, lock=lock)


def _check_names_fit(path: Path) -> None:
    """Every output file's (temporary) path fits the OS limits, checked before the first frame.

    A folder name just under the limit would otherwise lose the run when its last file is
    written.
    """
    folder = os.fsencode(str(path.absolute()))
    limits_at = next((p for p in [path, *path.parents] if p.exists()), Path("."))
    try:
        name_max = os.pathconf(limits_at, "PC_NAME_MAX")
        path_max = os.pathconf(limits_at, "PC_PATH_MAX")
    except (OSError, ValueError):  # the OS does not say: the common Linux limits
        name_max, path_max = 255, 4096
    longest = max(len(os.fsencode(name)) for name in OUTPUT_NAMES) + TEMP_EXTRA
    too_long = [part for part in path.parts if len(os.fsencode(part)) > name_max]
    if too_long or longest > name_max or len(folder) + 1 + longest >= path_max:
        raise OutputError(
            f"results folder {str(path)[:60]}... is too long: its files' paths would be "
            f"{len(folder) + 1 + longest} bytes, the limit is {path_max - 1} (and {name_max} "
            "per name); choose a shorter --out"
        )


def _take_lock(lock: Path) -> None:
    for _attempt in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                holder = int(lock.read_text().strip() or "0")
            except (OSError, ValueError):
                holder = 0
            if holder and holder != os.getpid() and _pid_alive(holder):
                raise OutputError(
                    f"results folder {lock.parent} is in use by another run (pid {holder}); "
                    "wait for it or choose another --out"
                ) from None
            lock.unlink(missing_ok=True)  # a stale lock left by a killed run
            continue
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
                raise OutputError(f"results folder {lock.parent} is not writable") from None
            raise OutputError(f"cannot lock results folder {lock.parent}: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return
    raise OutputError(f"cannot lock results folder {lock.parent}")


def versions() -> dict[str, Any]:
    """Versions of Python and the libraries that shape a run's numbers."""
    import cv2
    import numpy
    import scipy

    from . import __version__

    out: dict[str, Any] = {
        "pyvslam": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "numpy": numpy.__version__,
        "opencv": cv2.__version__,
        "scipy": scipy.__version__,
    }
    try:
        from importlib.metadata import version

        out["gtsam"] = version("gtsam")
        out["evo"] = version("evo")
    except Exception:  # metadata missing in odd installs: versions are informative only
        pass
    return out
