"""Property-based tests of the dataset parsers: TUM rgb.txt / groundtruth.txt, KITTI calib.txt /
times.txt / poses, ORB-SLAM3 camera files.

Two properties per parser:

1. round trip: a file written from random valid values parses back to exactly those values;
2. mutation: a valid file with dropped, duplicated or inserted tokens, garbage or non-UTF-8
   bytes, NaN/inf/huge numbers, empty lines, CRLF or no trailing newline either parses or
   raises a :class:`PyVslamError` naming the file (and a line that exists); never another
   exception type, never a hang.

Hypothesis runs derandomized (the same examples on every machine) with a moderate budget, so
the suite stays fast and repeatable.
"""

from __future__ import annotations

import contextlib
import re
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pyvslam.datasets.camera_file import read_camera_settings
from pyvslam.datasets.kitti import read_calib, read_kitti_poses, read_times
from pyvslam.datasets.tum import read_rgb_list, read_tum_trajectory
from pyvslam.errors import PyVslamError

ROUND_TRIPS = 150  # examples per round-trip property
MUTATIONS = 250  # examples per mutation property
HANG_SECONDS = 10  # a parser taking longer than this on a tiny file is hanging

FUZZ = settings(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# Tokens that break parsers in practice: non-finite and overflowing numbers, other number
# syntaxes, YAML syntax, comment and key markers, control characters, very long tokens.
NASTY_TOKENS = [
    "nan", "NaN", "inf", "-inf", "Infinity", ".nan", ".inf", "1e309", "-1e309", "1e-400",
    "1e308", "-0", "0x10", "1_0", "", "x", "#", ":", "P0:", "Camera.fx:", "\x00", "9" * 400,
    "[", "]", "{", "&a", "*a", "!!python/object:os.system", "%YAML:1.0", "---", "'", '"', "\t",
    "rgb/", "1.0.0", "--1", "+", "e5",
]  # fmt: skip
BAD_BYTES = [b"\xff", b"\xfe\xff", b"\xc3(", b"\x80\x81", b"\x00", b"\r", b"\x1b[0m"]


# ----------------------------------------------------------------------------- the harness


class Hang(Exception):
    """A parser ran past HANG_SECONDS."""


@contextlib.contextmanager
def no_hang(seconds: int = HANG_SECONDS) -> Iterator[None]:
    """Fail (instead of blocking CI) when the body runs longer than ``seconds``."""

    def alarm(signum: int, frame: Any) -> None:
        raise Hang(f"parser ran longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def only_project_errors(parse: Callable[[Path], Any], path: Path, data: bytes) -> Any:
    """Write ``data`` to ``path`` and parse it; only a PyVslamError naming the file may escape.

    Returns:
        The parsed value, or None when the parser rejected the file.
    """
    path.write_bytes(data)
    try:
        with no_hang():
            return parse(path)
    except PyVslamError as exc:
        message = str(exc)
        assert str(path) in message or str(path.parent) in message, message
        n_lines = len(data.decode("utf-8", errors="replace").splitlines()) + 1
        for line in re.findall(re.escape(str(path)) + r":(\d+)", message):
            assert 1 <= int(line) <= n_lines, f"line {line} of a {n_lines}-line file: {message}"
        return None


@st.composite
def mutated(draw: st.DrawFn, text: str) -> bytes:
    """``text`` after 1-4 token/line edits, then maybe byte-level damage."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        lines = _mutate_lines(draw, lines)
    data = "\n".join(lines)
    if draw(st.booleans()):
        data += "\n"  # else no trailing newline
    raw = data.encode("utf-8", errors="surrogatepass")
    if draw(st.booleans()):
        raw = raw.replace(b"\n", b"\r\n")
    op = draw(st.sampled_from(["none", "bytes", "bad", "truncate"]))
    pos = draw(st.integers(0, len(raw)))
    if op == "bytes":
        raw = raw[:pos] + draw(st.binary(min_size=1, max_size=8)) + raw[pos:]
    elif op == "bad":
        raw = raw[:pos] + draw(st.sampled_from(BAD_BYTES)) + raw[pos:]
    elif op == "truncate":
        raw = raw[:pos]
    return raw


def _mutate_lines(draw: st.DrawFn, lines: list[str]) -> list[str]:
    """One edit: drop/duplicate/insert/replace a token, or drop/duplicate/blank/swap a line."""
    lines = list(lines) or [""]
    i = draw(st.integers(0, len(lines) - 1))
    op = draw(
        st.sampled_from(["drop_tok", "dup_tok", "ins_tok", "rep_tok", "drop_line", "dup_line",
                         "blank", "swap"])
    )  # fmt: skip
    tokens = lines[i].split(" ")
    j = draw(st.integers(0, max(len(tokens) - 1, 0)))
    nasty = draw(st.one_of(st.sampled_from(NASTY_TOKENS), st.text(max_size=6)))
    if op == "drop_tok":
        del tokens[j]
    elif op == "dup_tok":
        tokens.insert(j, tokens[j])
    elif op == "ins_tok":
        tokens.insert(j, nasty)
    elif op == "rep_tok":
        tokens[j] = nasty
    elif op == "drop_line":
        return lines[:i] + lines[i + 1 :]
    elif op == "dup_line":
        return lines[: i + 1] + lines[i:]
    elif op == "blank":
        return lines[:i] + [draw(st.sampled_from(["", " ", "\t", "#"]))] + lines[i:]
    else:
        k = draw(st.integers(0, len(lines) - 1))
        lines[i], lines[k] = lines[k], lines[i]
        return lines
    lines[i] = " ".join(tokens)
    return lines


# ----------------------------------------------------------------------------- value strategies

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
seconds = st.floats(0.0, 2e9, allow_nan=False, allow_infinity=False)


def sorted_times(min_size: int = 1, max_size: int = 20) -> st.SearchStrategy[list[float]]:
    """Non-decreasing timestamps (duplicates allowed, as the loaders accept them)."""
    return st.lists(seconds, min_size=min_size, max_size=max_size).map(sorted)


@st.composite
def quaternions(draw: st.DrawFn) -> np.ndarray:
    """(4,) x y z w with a norm far enough from 0 to define a rotation."""
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 0.1:
        q[3] = 1.0
    return q


@st.composite
def rotations(draw: st.DrawFn, n: int) -> np.ndarray:
    """(n, 3, 3) random rotations, from a drawn seed."""
    seed = draw(st.integers(0, 2**32 - 1))
    return Rotation.random(n, random_state=seed).as_matrix().reshape(n, 3, 3)


def _num(x: float) -> str:
    return repr(float(x))  # shortest text that reads back bit for bit


# ----------------------------------------------------------------------------- TUM

VALID_RGB = "# color images\n# timestamp filename\n1.0 rgb/1.0.png\n1.5 rgb/1.5.png\n2.0 rgb/2.png\n"
VALID_GT = "# ground truth\n1.0 0 0 0 0 0 0 1\n1.5 0.1 0.2 0.3 0 0 0.3826834 0.9238795\n2.0 1 2 3 0.5 0.5 0.5 0.5\n"


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    stamps=sorted_times(),
    names=st.lists(st.from_regex(r"rgb/[A-Za-z0-9_.-]{1,16}\.png", fullmatch=True), min_size=20, max_size=20),
    comments=st.booleans(),
)
def test_rgb_txt_round_trip(tmp_path, stamps, names, comments):
    rows = [f"{_num(t)} {name}" for t, name in zip(stamps, names)]
    header = "# timestamp filename\n\n" if comments else ""
    (tmp_path / "rgb.txt").write_text(header + "\n".join(rows) + "\n")
    got_stamps, got_paths = read_rgb_list(tmp_path / "rgb.txt")
    np.testing.assert_array_equal(got_stamps, stamps)
    assert got_paths == [tmp_path / name for name in names[: len(stamps)]]


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_RGB), st.binary(max_size=64)))
def test_rgb_txt_mutations(tmp_path, data):
    got = only_project_errors(read_rgb_list, tmp_path / "rgb.txt", data)
    if got is not None:
        stamps, paths = got
        assert len(stamps) == len(paths) >= 1
        assert np.all(np.isfinite(stamps)) and np.all(np.diff(stamps) >= 0)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    stamps=sorted_times(),
    positions=st.lists(st.tuples(finite, finite, finite), min_size=20, max_size=20),
    quats=st.lists(quaternions(), min_size=20, max_size=20),
)
def test_groundtruth_round_trip(tmp_path, stamps, positions, quats):
    n = len(stamps)
    rows = [
        " ".join(_num(v) for v in (t, *p, *q)) for t, p, q in zip(stamps, positions, quats)
    ]
    path = tmp_path / "groundtruth.txt"
    path.write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n")
    traj = read_tum_trajectory(path)
    np.testing.assert_array_equal(traj.timestamps, stamps)
    np.testing.assert_array_equal(traj.T_world_cam[:, :3, 3], np.array(positions[:n]))
    expected = Rotation.from_quat(np.array(quats[:n])).as_matrix()
    np.testing.assert_allclose(traj.T_world_cam[:, :3, :3], expected, atol=1e-12)


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_GT), st.binary(max_size=64)))
def test_groundtruth_mutations(tmp_path, data):
    traj = only_project_errors(read_tum_trajectory, tmp_path / "groundtruth.txt", data)
    if traj is not None:
        assert np.all(np.diff(traj.timestamps) >= 0)
        assert np.all(np.isfinite(traj.T_world_cam))


# ----------------------------------------------------------------------------- KITTI

VALID_CALIB = (
    "P0: 7.070912e+02 0.0 6.018873e+02 0.0 0.0 7.070912e+02 1.831104e+02 0.0 0.0 0.0 1.0 0.0\n"
    "P1: 7.070912e+02 0.0 6.018873e+02 -3.798145e+02 0.0 7.070912e+02 1.831104e+02 0.0 0.0 0.0 1.0 0.0\n"
)
VALID_TIMES = "0.000000e+00\n1.036236e-01\n2.072472e-01\n3.108708e-01\n"
VALID_POSES = (
    "1 0 0 0 0 1 0 0 0 0 1 0\n"
    "9.999e-01 -1.4e-03 1.2e-02 -1.9e-02 1.4e-03 1.0e+00 -4.0e-04 -2.0e-03 "
    "-1.2e-02 4.2e-04 9.999e-01 4.9e-01\n"
)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(stamps=sorted_times(), scientific=st.booleans())
def test_times_round_trip(tmp_path, stamps, scientific):
    text = "".join((f"{t:.17e}" if scientific else _num(t)) + "\n" for t in stamps)
    (tmp_path / "times.txt").write_text(text)
    np.testing.assert_array_equal(read_times(tmp_path / "times.txt"), stamps)


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_TIMES), st.binary(max_size=64)))
def test_times_mutations(tmp_path, data):
    stamps = only_project_errors(read_times, tmp_path / "times.txt", data)
    if stamps is not None:
        assert len(stamps) >= 1 and np.all(np.isfinite(stamps)) and np.all(np.diff(stamps) >= 0)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    n=st.integers(1, 4),
    values=st.lists(finite, min_size=48, max_size=48),
    focal=st.tuples(st.floats(1.0, 5e3), st.floats(1.0, 5e3)),
)
def test_calib_round_trip(tmp_path, n, values, focal):
    mats = np.array(values).reshape(4, 3, 4)[:n]
    mats[:, 0, 0], mats[:, 1, 1] = focal
    text = "".join(f"P{k}: " + " ".join(_num(v) for v in m.ravel()) + "\n" for k, m in enumerate(mats))
    (tmp_path / "calib.txt").write_text(text)
    calib = read_calib(tmp_path / "calib.txt")
    assert sorted(calib) == [f"P{k}" for k in range(n)]
    for k, m in enumerate(mats):
        np.testing.assert_array_equal(calib[f"P{k}"], m)


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_CALIB), st.binary(max_size=64)))
def test_calib_mutations(tmp_path, data):
    calib = only_project_errors(read_calib, tmp_path / "calib.txt", data)
    if calib is not None:
        assert calib["P0"].shape == (3, 4) and calib["P0"][0, 0] > 0 and calib["P0"][1, 1] > 0


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    n=st.integers(1, 12),
    extra=st.integers(0, 3),
    data=st.data(),
)
def test_kitti_poses_round_trip(tmp_path, n, extra, data):
    R = data.draw(rotations(n + extra))
    t = np.array(data.draw(st.lists(finite, min_size=3 * (n + extra), max_size=3 * (n + extra))))
    rows = np.concatenate([R, t.reshape(-1, 3, 1)], axis=2)
    (tmp_path / "07.txt").write_text("".join(" ".join(map(_num, r.ravel())) + "\n" for r in rows))
    poses = read_kitti_poses(tmp_path / "07.txt", n)  # rows past the frames are ignored
    assert poses.shape == (n, 4, 4)
    np.testing.assert_array_equal(poses[:, :3, :], rows[:n])
    np.testing.assert_array_equal(poses[:, 3, :], np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_POSES), st.binary(max_size=64)))
def test_kitti_poses_mutations(tmp_path, data):
    poses = only_project_errors(lambda p: read_kitti_poses(p, 2), tmp_path / "07.txt", data)
    if poses is not None:
        assert poses.shape == (2, 4, 4) and np.all(np.isfinite(poses))


# ----------------------------------------------------------------------------- camera files

CAMERA_FIELDS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
VALID_CAMERA = """%YAML:1.0
Camera.type: "PinHole"
Camera.fx: 707.0912
Camera.fy: 707.0912
Camera.cx: 601.8873
Camera.cy: 183.1104
Camera.k1: 0.0
Camera.k2: 0.0
Camera.p1: 0.0
Camera.p2: 0.0
Camera.width: 1226
Camera.height: 370
Camera.fps: 10
"""


unit = st.floats(0.0, 1.0)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    values=st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5),  # |k|, |p| within a lens's
    centre=st.tuples(unit, unit),  # the principal point, as a share of the image size
    focal=st.tuples(st.floats(0.05, 1e3), st.floats(0.05, 1e3)),  # per pixel of width, height
    size=st.tuples(st.integers(1, 10_000), st.integers(1, 10_000)),
    fps=st.one_of(st.none(), st.floats(1e-3, 1e3)),
    prefix=st.sampled_from(["Camera.", "Camera1."]),
    header=st.booleans(),
    order=st.randoms(use_true_random=False),
)
def test_camera_file_round_trip(tmp_path, values, centre, focal, size, fps, prefix, header, order):
    fields = dict(zip(CAMERA_FIELDS[4:], values))
    fields["fx"], fields["fy"] = focal[0] * size[0], focal[1] * size[1]
    fields["cx"], fields["cy"] = centre[0] * size[0], centre[1] * size[1]
    lines = [f"{prefix}{k}: {_num(v)}" for k, v in fields.items()]
    lines += [f"{prefix}width: {size[0]}", f"{prefix}height: {size[1]}"]
    if fps is not None:
        lines.append(f"{prefix}fps: {_num(fps)}")
    order.shuffle(lines)
    path = tmp_path / "camera.yaml"
    path.write_text(("%YAML:1.0\n" if header else "") + "\n".join(lines) + "\n")
    got = read_camera_settings(path)
    cam = got.camera
    assert (cam.width, cam.height) == size
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == tuple(fields[k] for k in ("fx", "fy", "cx", "cy"))
    assert cam.dist == tuple(fields[k] for k in ("k1", "k2", "p1", "p2", "k3"))
    assert got.fps == fps


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_CAMERA), st.binary(max_size=64)))
def test_camera_file_mutations(tmp_path, data):
    got = only_project_errors(read_camera_settings, tmp_path / "camera.yaml", data)
    if got is not None:
        cam = got.camera
        assert cam.fx > 0 and cam.fy > 0 and cam.width >= 1 and cam.height >= 1
        assert np.all(np.isfinite([cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist]))


def test_harness_catches_a_foreign_exception(tmp_path):
    """The mutation harness itself must fail on a parser that leaks a non-project error."""

    def leaky(path: Path) -> None:
        raise ValueError("not ours")

    with pytest.raises(ValueError):
        only_project_errors(leaky, tmp_path / "x.txt", b"1\n")
