"""Trajectory and map files: TUM, KITTI, PLY, JSON. The only place poses meet file formats.

Every writer is atomic (:func:`atomic_write`): it writes a temporary file in the destination's
folder, flushes and fsyncs it, then renames it over the destination, so a crash or an error in
the middle never leaves a truncated file and an older file of the same name stays intact.

Formats:
    TUM: one pose per line, ``t tx ty tz qx qy qz qw`` (seconds, metres, Hamilton quaternion
        x, y, z, w of ``T_world_cam``'s rotation); ``#`` starts a comment.
    KITTI: one pose per line, the 12 numbers of the 3x4 ``T_world_cam`` row-major; no times
        (they live in a separate ``times.txt``, one number per line).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import logging
import math
import os
import secrets
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import OutputError, TrajectoryFileError, not_found, where
from .types import Trajectory

logger = logging.getLogger(__name__)

Source = str | os.PathLike | IO[str]

QUAT_NORM_TOLERANCE = 0.1  # farther from 1 than this is a wrong column, not rounding
ROTATION_TOLERANCE = 1e-3  # max |R^T R - I| accepted in a KITTI row (files hold ~7 digits)


def current_umask() -> int:
    """The process's umask, read without changing it where Linux tells (``/proc/self/status``).

    ``os.umask`` can only be read by setting it, which races with other threads creating files.
    """
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def make_temp_dir(parent: Path, prefix: str, suffix: str = "") -> Path:
    """A new folder in ``parent`` with the permissions a plain ``mkdir`` would give it.

    ``tempfile.mkdtemp`` makes it 0700, which a folder renamed into place would keep.
    """
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=prefix, suffix=suffix))
    os.chmod(tmp, 0o777 & ~current_umask())
    return tmp


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success, fsync it and rename it onto ``path``.

    Args:
        path: destination file; its folder is created if missing.
        mode: ``"w"`` (text, UTF-8) or ``"wb"`` (binary).

    Yields:
        The open temporary file. If the ``with`` body raises, the temporary file is removed,
        ``path`` is left as it was, and the exception propagates.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Named here, not by tempfile.mkstemp: a Ctrl-C can land anywhere, also between the file's
        # creation and the moment its name is known, and the clean-up below needs the name first.
        while True:
            tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
            try:  # O_EXCL: never another's file; the umask applies as it would to open(path, "w")
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
                break
            except FileExistsError:
                tmp = None
        encoding = None if "b" in mode else "utf-8"
        with os.fdopen(fd, mode, encoding=encoding) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk (ENOSPC) or a vanished folder: the user's to fix
        _remove_quietly(tmp)
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    except BaseException:  # the writer's own error, or an interrupt
        _remove_quietly(tmp)
        raise


def _remove_quietly(tmp: Path | None) -> None:
    """Remove an unfinished temporary file, if there is one (after a rename there is none)."""
    if tmp is not None:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def poses_from_tq(positions: np.ndarray, quats_xyzw: np.ndarray) -> np.ndarray:
    """Build ``T_world_cam`` from positions and quaternions.

    Args:
        positions: (N, 3) camera centres in the world frame.
        quats_xyzw: (N, 4) rotation quaternions (x, y, z, w); normalized here.

    Returns:
        (N, 4, 4) float64 transforms.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    T = np.tile(np.eye(4), (len(positions), 1, 1))
    if len(positions):
        T[:, :3, :3] = Rotation.from_quat(np.asarray(quats_xyzw, np.float64)).as_matrix()
    T[:, :3, 3] = positions
    return T


def tq_from_poses(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split ``T_world_cam`` (N, 4, 4) into positions (N, 3) and unit quaternions (N, 4) xyzw.

    The quaternion sign is chosen with w >= 0 so that files are reproducible.
    """
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64).reshape(-1, 4, 4)
    if not len(T_world_cam):
        return np.zeros((0, 3)), np.zeros((0, 4))
    quats = Rotation.from_matrix(T_world_cam[:, :3, :3]).as_quat()
    quats[quats[:, 3] < 0] *= -1.0
    return T_world_cam[:, :3, 3].copy(), quats


@contextlib.contextmanager
def _open_text(source: Source) -> Iterator[tuple[IO[str], str]]:
    """Yield (text handle, name for messages) for a path or an already open text stream."""
    if hasattr(source, "read"):
        yield source, str(getattr(source, "name", "<stream>"))  # type: ignore[misc]
        return
    path = Path(source)  # type: ignore[arg-type]
    if not path.is_file():
        raise TrajectoryFileError(not_found(path, "trajectory file"))
    # Undecodable bytes become U+FFFD, so the row holding them is rejected with its line number.
    with open(path, encoding="utf-8", errors="replace") as handle:
        yield handle, str(path)


def _numeric_rows(source: Source) -> Iterator[tuple[str, int, np.ndarray]]:
    """Yield (file name, 1-based line number, float64 values) for every non-comment line.

    Values may be separated by spaces, tabs or commas. Non-numbers and NaN/inf are rejected
    with the file and line.
    """
    with _open_text(source) as (handle, name):
        for number, line in enumerate(handle, start=1):
            text = line.split("#", 1)[0].replace(",", " ").strip()
            if not text:
                continue
            try:
                values = np.array([float(v) for v in text.split()], dtype=np.float64)
            except ValueError:
                raise TrajectoryFileError(
                    f"{where(name, number)}: expected numbers, got {line.strip()!r}"
                ) from None
            if not np.all(np.isfinite(values)):
                raise TrajectoryFileError(f"{where(name, number)}: NaN or inf in {line.strip()!r}")
            yield name, number, values


def count_columns(source: Source) -> int:
    """Number of values on the first data line of a trajectory file (8 = TUM, 12 = KITTI)."""
    for _, _, values in _numeric_rows(source):
        return len(values)
    raise TrajectoryFileError(f"trajectory file {source} holds no poses")


def read_tum(source: Source) -> Trajectory:
    """Read a TUM trajectory (``t tx ty tz qx qy qz qw`` per line).

    Args:
        source: a path or an open text stream (``io.StringIO`` works).

    Returns:
        The trajectory, rows in file order; quaternions normalized.

    Raises:
        TrajectoryFileError: a row without 8 numbers, NaN/inf, a quaternion whose norm is not
            close to 1 (usually shuffled columns), or timestamps that decrease, with file:line.
    """
    times: list[float] = []
    rows: list[np.ndarray] = []
    for name, number, values in _numeric_rows(source):
        if len(values) != 8:
            raise TrajectoryFileError(
                f"{where(name, number)}: expected 8 values 't tx ty tz qx qy qz qw', "
                f"got {len(values)}"
            )
        norm = float(np.linalg.norm(values[4:]))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise TrajectoryFileError(
                f"{where(name, number)}: quaternion (qx qy qz qw) has norm {norm:.4g}, expected 1"
            )
        if times and values[0] < times[-1]:
            raise TrajectoryFileError(
                f"{where(name, number)}: timestamp {values[0]:.6f} is before the previous "
                f"{times[-1]:.6f}; expected non-decreasing times"
            )
        times.append(float(values[0]))
        rows.append(values[1:])
    data = np.array(rows, dtype=np.float64).reshape(-1, 7)
    return Trajectory(np.array(times, dtype=np.float64), poses_from_tq(data[:, :3], data[:, 3:]))


def _check_finite(path: str | os.PathLike, traj: Trajectory) -> None:
    """ValueError naming the first pose with NaN/inf: such a file would not read back."""
    bad = np.flatnonzero(~np.isfinite(traj.T_world_cam).all(axis=(1, 2)))
    if len(bad):
        raise ValueError(f"cannot write {path}: pose {bad[0]} (of {len(traj)}) has NaN or inf")


def write_tum(path: str | os.PathLike, traj: Trajectory) -> None:
    """Write ``traj`` as a TUM file (readable by ``evo_ape tum``); atomic."""
    _check_finite(path, traj)
    positions, quats = tq_from_poses(traj.T_world_cam)
    with atomic_write(path) as handle:
        for t, p, q in zip(traj.timestamps, positions, quats, strict=True):
            numbers = " ".join(f"{v:.12g}" for v in (*p, *q))
            handle.write(f"{t:.6f} {numbers}\n")


def read_times(source: Source) -> np.ndarray:
    """Read a KITTI ``times.txt`` (one number of seconds per line) as (N,) float64."""
    times = []
    for name, number, values in _numeric_rows(source):
        if len(values) != 1:
            raise TrajectoryFileError(
                f"{where(name, number)}: expected one timestamp per line, got {len(values)} values"
            )
        times.append(values[0])
    return np.array(times, dtype=np.float64)


def read_kitti(source: Source, timestamps: np.ndarray | None = None) -> Trajectory:
    """Read a KITTI pose file (12 numbers per line: 3x4 ``T_world_cam`` row-major).

    Args:
        source: a path or an open text stream.
        timestamps: (N,) seconds, one per row (from ``times.txt``); default 0, 1, 2, ...

    Raises:
        TrajectoryFileError: a row without 12 numbers, a rotation block that is not a rotation,
            or a timestamp count that differs from the row count.
    """
    poses = []
    name = str(getattr(source, "name", source))
    for name, number, values in _numeric_rows(source):
        if len(values) != 12:
            raise TrajectoryFileError(
                f"{where(name, number)}: expected 12 values (3x4 pose, row-major), "
                f"got {len(values)}"
            )
        T = np.eye(4)
        T[:3, :] = values.reshape(3, 4)
        R = T[:3, :3]
        with np.errstate(over="ignore", invalid="ignore"):  # huge entries: inf or nan, refused
            error, det = np.abs(R.T @ R - np.eye(3)).max(), np.linalg.det(R)
        if not (error <= ROTATION_TOLERANCE and det > 0):
            raise TrajectoryFileError(
                f"{where(name, number)}: the 3x3 block is not a rotation matrix"
            )
        poses.append(T)
    T_world_cam = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
    if timestamps is None:
        timestamps = np.arange(len(T_world_cam), dtype=np.float64)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    if len(timestamps) != len(T_world_cam):
        raise TrajectoryFileError(
            f"{name}: {len(T_world_cam)} poses but {len(timestamps)} timestamps; "
            "expected one timestamp per pose"
        )
    return Trajectory(timestamps, T_world_cam)


def write_kitti(path: str | os.PathLike, traj: Trajectory) -> None:
    """Write ``traj`` as a KITTI pose file (timestamps are not written); atomic."""
    _check_finite(path, traj)
    with atomic_write(path) as handle:
        for T in traj.T_world_cam:
            handle.write(" ".join(f"{v:.12e}" for v in T[:3, :].ravel()) + "\n")


def read_trajectory(
    path: str | os.PathLike, times_path: str | os.PathLike | None = None
) -> Trajectory:
    """Read a TUM (8 columns) or KITTI (12 columns) file, telling them apart by column count.

    Args:
        path: the trajectory file.
        times_path: for KITTI files, a ``times.txt`` giving each row's timestamp.
    """
    columns = count_columns(path)
    if columns == 8:
        if times_path is not None:
            raise TrajectoryFileError(
                f"{path} is a TUM file with its own timestamps; "
                "a times file applies to KITTI files only"
            )
        return read_tum(path)
    if columns == 12:
        times = read_times(times_path) if times_path is not None else None
        return read_kitti(path, times)
    raise TrajectoryFileError(
        f"{path}: first pose line has {columns} values; expected 8 (TUM) or 12 (KITTI)"
    )


def write_ply(
    path: str | os.PathLike, points_xyz: np.ndarray, colors: np.ndarray | None = None
) -> None:
    """Write a point cloud as ASCII PLY; atomic.

    Args:
        path: destination ``.ply`` file.
        points_xyz: (N, 3) float world coordinates.
        colors: optional (N, 3) uint8 RGB.
    """
    points_xyz = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    if colors is not None:
        colors = np.asarray(colors).reshape(-1, 3)
        if len(colors) != len(points_xyz) or colors.dtype != np.uint8:
            raise ValueError(
                f"colors must be ({len(points_xyz)}, 3) uint8, got {colors.shape} {colors.dtype}"
            )
    header = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(points_xyz)}",
        "property double x",
        "property double y",
        "property double z",
    ]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    with atomic_write(path) as handle:
        handle.write("\n".join(header) + "\n")
        for i, p in enumerate(points_xyz):
            line = f"{p[0]:.9g} {p[1]:.9g} {p[2]:.9g}"
            if colors is not None:
                line += " {} {} {}".format(*colors[i])
            handle.write(line + "\n")


def read_ply(source: Source) -> tuple[np.ndarray, np.ndarray | None]:
    """Read an ASCII PLY written by :func:`write_ply`.

    Returns:
        (N, 3) float64 points and (N, 3) uint8 colours, or None when the file has none.
    """
    with _open_text(source) as (handle, name):
        lines = handle.read().splitlines()
    try:
        end = lines.index("end_header")
    except ValueError:
        raise TrajectoryFileError(f"{name}: no 'end_header' line; expected an ASCII PLY") from None
    if lines[0] != "ply" or "format ascii 1.0" not in lines[:end]:
        raise TrajectoryFileError(f"{name}:1: expected an ASCII PLY header ('ply', 'format ascii')")
    header = lines[:end]
    count = next((int(h.split()[2]) for h in header if h.startswith("element vertex")), 0)
    has_color = "property uchar red" in header
    body = lines[end + 1 : end + 1 + count]
    if len(body) != count:
        raise TrajectoryFileError(f"{name}: header promises {count} vertices, file has {len(body)}")
    values = np.array([row.split() for row in body], dtype=np.float64).reshape(count, -1)
    colors = values[:, 3:6].astype(np.uint8) if has_color else None
    return values[:, :3], colors


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays/scalars, paths, enums and dataclasses to plain JSON values.

    NaN and inf become ``null`` (JSON has no such numbers).
    """
    if isinstance(obj, enum.Enum):
        return obj.name
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v) for v in items]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def _json_key(key: Any) -> str:
    if isinstance(key, enum.Enum):
        return key.name
    return str(to_jsonable(key))


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON (numpy values converted, see :func:`to_jsonable`); atomic."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
    with atomic_write(path) as handle:
        handle.write(text + "\n")


def make_writable_dir(folder: Path, error: type[Exception], what: str) -> None:
    """Create ``folder`` (and its parents) and check it can be written into, or raise ``error``
    naming it as ``what`` (``"results folder"``)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"cannot create {what} {folder}: {exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise error(f"{what} {folder} is not writable")
