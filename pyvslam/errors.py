"""One exception family for everything pyvslam reports to a user.

Every message says what was expected and where (file, line, sequence), so the command line can
print it as a single line and exit 1. Expected per-frame failures (tracking lost, too few
matches) are *not* exceptions: they are counted states (see :class:`pyvslam.types.TrackState`).
"""

from __future__ import annotations


class PyVslamError(Exception):
    """Base class of every error pyvslam raises on purpose."""


class ConfigError(PyVslamError):
    """A configuration key, value or command-line argument is wrong."""


class DatasetError(PyVslamError):
    """A sequence is missing, or one of its files is malformed."""


class SetupError(DatasetError):
    """A sequence's images cannot work with its camera (another size, a depth not read)."""


class CameraError(DatasetError):
    """A camera file is missing a field or holds an impossible value."""


class DownloadError(DatasetError):
    """A dataset archive could not be fetched, verified or extracted."""


class EvaluationError(PyVslamError):
    """Trajectories cannot be read, associated or aligned."""


class TrajectoryFileError(DatasetError, EvaluationError):
    """A trajectory file (TUM, KITTI, times.txt) is missing or malformed.

    It is both a :class:`DatasetError` (ground truth of a sequence) and an
    :class:`EvaluationError` (an estimate given to ``eval``), so either may catch it.
    """


class FilterError(PyVslamError):
    """A keypoint filter could not be built or returned something invalid."""


class ModelError(FilterError):
    """A detector model file is missing, corrupt or does not fit the filter."""


class BackendError(PyVslamError):
    """The optimizer could not be reached in time (a hung helper process)."""


class UsageError(PyVslamError):
    """A public function was called out of order (``process`` after ``finish``)."""


class MapError(PyVslamError):
    """The map was written against its rules (a program error, never bad input)."""


class OutputError(PyVslamError):
    """A results folder cannot be written, or is in use by another run."""


def not_found(path: object, what: str, folder: bool = False) -> str:
    """The message for a ``what`` (``"video file"``) at ``path`` that is not usable as one.

    It says whether the path is missing or is the wrong kind (a folder where a file is
    expected, or the reverse), so a user sees which mistake it was.
    """
    from pathlib import Path

    p = Path(str(path))
    if folder and p.is_file():
        return f"{what} {p} is a file; expected a folder"
    if not folder and p.is_dir():
        return f"{what} {p} is a folder; expected a file"
    return f"{what} {p} not found"


def where(path: object, line: int | None = None) -> str:
    """Format a location for an error message: ``path`` or ``path:line``."""
    return f"{path}:{line}" if line is not None else f"{path}"


def interrupt_in_chain(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt behind ``exc``, if ``exc`` is one or was caused by one.

    Ctrl-C or SIGTERM raises KeyboardInterrupt wherever the main thread is. When that is a
    Python callback inside compiled code (numba calls back into Python to rebuild some
    objects), the compiled function reports it as a SystemError whose cause is the interrupt;
    this finds the interrupt again so the run still ends as interrupted.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None
