"""Property-based tests of the trajectory files (pyvslam.io) and the command-line config values.

Same two properties as tests/test_fuzz_parsers.py (whose harness this reuses): random valid
inputs round-trip exactly, mutated ones parse or raise a :class:`PyVslamError` with the file and
line, never another exception and never a hang.
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pyvslam import io
from pyvslam.config import ORDERED, VOConfig, override, parse_key_values
from pyvslam.errors import ConfigError, PyVslamError
from pyvslam.types import Trajectory
from tests.test_fuzz_parsers import (
    FUZZ,
    MUTATIONS,
    NASTY_TOKENS,
    ROUND_TRIPS,
    VALID_GT,
    VALID_POSES,
    VALID_TIMES,
    _num,
    finite,
    mutated,
    no_hang,
    only_project_errors,
    quaternions,
    rotations,
    sorted_times,
)

# ----------------------------------------------------------------------------- trajectories


@st.composite
def trajectories(draw: st.DrawFn, max_size: int = 15) -> Trajectory:
    """A random trajectory: non-decreasing microsecond timestamps, random rotations."""
    n = draw(st.integers(0, max_size))
    micros = sorted(draw(st.lists(st.integers(0, 2 * 10**15), min_size=n, max_size=n)))
    T = np.tile(np.eye(4), (n, 1, 1))
    if n:
        T[:, :3, :3] = draw(rotations(n))
        T[:, :3, 3] = np.array(draw(st.lists(finite, min_size=3 * n, max_size=3 * n))).reshape(n, 3)
    return Trajectory(np.array(micros, dtype=np.float64) / 1e6, T)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(traj=trajectories())
def test_write_then_read_tum(tmp_path, traj):
    path = tmp_path / "trajectory.tum"
    io.write_tum(path, traj)
    got = io.read_tum(path) if len(traj) else None
    if got is None:
        assert path.read_text() == ""
        return
    # Timestamps are written with 6 decimals (microseconds), poses with 12 significant digits.
    np.testing.assert_allclose(got.timestamps, traj.timestamps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.T_world_cam, traj.T_world_cam, rtol=1e-11, atol=1e-9)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(
    stamps=sorted_times(),
    positions=st.lists(st.tuples(finite, finite, finite), min_size=20, max_size=20),
    quats=st.lists(quaternions(), min_size=20, max_size=20),
    separator=st.sampled_from([" ", "\t", ", ", "  "]),
)
def test_read_tum_exact_values(tmp_path, stamps, positions, quats, separator):
    n = len(stamps)
    quats = [q / np.linalg.norm(q) for q in quats[:n]]  # io.read_tum wants |q| close to 1
    rows = [separator.join(map(_num, (t, *p, *q))) for t, p, q in zip(stamps, positions, quats)]
    path = tmp_path / "est.txt"
    path.write_text("# t tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n")
    traj = io.read_tum(path)
    np.testing.assert_array_equal(traj.timestamps, stamps)
    np.testing.assert_array_equal(traj.T_world_cam[:, :3, 3], np.array(positions[:n]))
    np.testing.assert_allclose(
        traj.T_world_cam[:, :3, :3], Rotation.from_quat(np.array(quats)).as_matrix(), atol=1e-12
    )


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(traj=trajectories(), with_times=st.booleans())
def test_write_then_read_kitti(tmp_path, traj, with_times):
    path = tmp_path / "trajectory.kitti"
    io.write_kitti(path, traj)
    times = traj.timestamps if with_times else None
    got = io.read_kitti(path, times)
    assert len(got) == len(traj)
    np.testing.assert_allclose(got.T_world_cam, traj.T_world_cam, rtol=1e-11, atol=1e-9)
    expected = traj.timestamps if with_times else np.arange(len(traj), dtype=np.float64)
    np.testing.assert_array_equal(got.timestamps, expected)


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_GT), st.binary(max_size=64)))
def test_read_tum_mutations(tmp_path, data):
    traj = only_project_errors(io.read_tum, tmp_path / "est.tum", data)
    if traj is not None:
        assert np.all(np.isfinite(traj.T_world_cam)) and np.all(np.diff(traj.timestamps) >= 0)


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_POSES), st.binary(max_size=64)))
def test_read_kitti_mutations(tmp_path, data):
    traj = only_project_errors(io.read_kitti, tmp_path / "est.kitti", data)
    if traj is not None:
        R = traj.T_world_cam[:, :3, :3]
        assert np.all(np.isfinite(traj.T_world_cam))
        err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(initial=0.0)
        assert err <= io.ROTATION_TOLERANCE


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_TIMES), st.binary(max_size=64)))
def test_read_times_mutations(tmp_path, data):
    times = only_project_errors(io.read_times, tmp_path / "times.txt", data)
    if times is not None:
        assert np.all(np.isfinite(times))


@settings(FUZZ, max_examples=MUTATIONS)
@given(data=st.one_of(mutated(VALID_GT), mutated(VALID_POSES), st.binary(max_size=64)))
def test_read_trajectory_mutations(tmp_path, data):
    only_project_errors(io.read_trajectory, tmp_path / "est.txt", data)


def test_kitti_rotation_overflow_is_rejected(tmp_path):
    """Huge entries overflow R^T R to inf - inf = NaN, which must not pass the rotation check."""
    path = tmp_path / "est.kitti"
    path.write_text("1e200 -1e200 0 0 1e200 1e200 0 0 0 0 1 0\n")
    assert only_project_errors(io.read_kitti, path, path.read_bytes()) is None


# ----------------------------------------------------------------------------- config values


def _leaf_fields(cfg: object, prefix: str = "") -> list[tuple[str, type]]:
    """Every dotted key of a config dataclass with its type: [("features.n_features", int)]."""
    out = []
    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += _leaf_fields(value, prefix + f.name + ".")
        else:
            out.append((prefix + f.name, hints[f.name]))
            RANGES[prefix + f.name] = f.metadata.get("range")
    return out


RANGES: dict[str, object] = {}  # each numeric key's declared range (config.Range)


def _text_in_range(key: str, kind: type) -> st.SearchStrategy[str]:
    """Values the key accepts: numbers within its declared range, as text."""
    rng = RANGES.get(key)
    if kind is int:
        return st.integers(int(rng.lo) + rng.lo_open, int(rng.hi) - rng.hi_open).map(str)
    return st.floats(rng.lo, rng.hi, exclude_min=rng.lo_open, exclude_max=rng.hi_open).map(_num)


def _is_choice(kind: object) -> bool:
    return typing.get_origin(kind) is typing.Literal


LEAVES = _leaf_fields(VOConfig())
TEXT_OF = {
    int: st.integers(-(10**12), 10**12).map(str),
    float: finite.map(_num),
    bool: st.sampled_from(["true", "false", "1", "0", "yes", "no", "on", "off", "True", " off "]),
    str: st.text(max_size=10).map(str.strip),
}
TRUTH = {"true": True, "1": True, "yes": True, "on": True}


def _expected(kind: type, text: str) -> object:
    if _is_choice(kind):
        return text
    if kind is bool:
        return TRUTH.get(text.strip().lower(), False)
    return kind(text)


@st.composite
def overrides(draw: st.DrawFn) -> dict[str, str]:
    picked = draw(st.lists(st.sampled_from(LEAVES), max_size=6, unique=True))
    def text_of(key: str, kind: type) -> st.SearchStrategy[str]:
        if _is_choice(kind):
            return st.sampled_from(typing.get_args(kind))
        return _text_in_range(key, kind) if kind in (int, float) else TEXT_OF[kind]

    return {key: draw(text_of(key, kind)) for key, kind in picked}


def _in_order(cfg_changes: dict[str, str]) -> bool:
    """Whether the keys that limit each other (config.ORDERED) keep their order."""
    merged = {k: float(v) for k, v in cfg_changes.items() if RANGES.get(k)}
    for small, large, strict in ORDERED:
        a = merged.get(small, _default(small))
        b = merged.get(large, _default(large))
        if a > b or (strict and a == b):
            return False
    return True


def _default(key: str) -> float:
    section, _, name = key.partition(".")
    return getattr(getattr(VOConfig(), section), name)


@settings(FUZZ, max_examples=ROUND_TRIPS)
@given(changes=overrides())
def test_override_round_trip(changes):
    items = [f"{key}={value}" for key, value in changes.items()]
    parsed = parse_key_values(items, "--set")
    assert parsed == {k: v.strip() for k, v in changes.items()}
    assume(_in_order(parsed))  # out of order is refused (test_bad_inputs)
    cfg = override(VOConfig(), parsed)
    kinds = dict(LEAVES)
    for key, text in parsed.items():
        section, _, name = key.partition(".")
        assert getattr(getattr(cfg, section), name) == _expected(kinds[key], text)
    untouched = {k for k, _ in LEAVES} - set(parsed)
    for key in untouched:
        section, _, name = key.partition(".")
        assert getattr(getattr(cfg, section), name) == getattr(getattr(VOConfig(), section), name)


key_text = st.one_of(
    st.sampled_from([k for k, _ in LEAVES]),
    st.sampled_from(["features", "features.", ".n_features", "features..n_features", "x.y.z", ""]),
    st.text(max_size=12),
)
value_text = st.one_of(st.sampled_from(NASTY_TOKENS), st.text(max_size=12))


@settings(FUZZ, max_examples=MUTATIONS)
@given(items=st.lists(st.one_of(st.tuples(key_text, value_text).map("=".join), st.text(max_size=12)),
                      max_size=5))
def test_key_values_mutations(items):
    with no_hang():
        try:
            parsed = parse_key_values(items, "--set")
            cfg = override(VOConfig(), parsed)
        except PyVslamError as exc:
            assert isinstance(exc, ConfigError)
            assert "--set" in str(exc) or "config key" in str(exc), str(exc)
            return
    for key, kind in LEAVES:
        section, _, name = key.partition(".")
        value = getattr(getattr(cfg, section), name)
        if _is_choice(kind):
            assert value in typing.get_args(kind)
            continue
        assert type(value) is kind
        if kind is float:
            assert not np.isnan(value), f"{key} accepted NaN"
