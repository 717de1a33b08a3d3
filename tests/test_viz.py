"""The rerun viewer: a recorded run and a replay, read back with rerun's own reader and CLI.

The recording tests need the ``viz`` extra (rerun-sdk); without it they are skipped. The map
archive, ``frames.npz`` and the install hint are checked without rerun.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import pyvslam
from pyvslam import io
from pyvslam.errors import ConfigError
from pyvslam.mapping.map import Map
from pyvslam.types import Keypoints

N_FRAMES = 20  # of the demo clip: initialization, tracking and several keyframes


def _has_rerun() -> bool:
    try:
        import rerun  # noqa: F401
    except ImportError:
        return False
    return True


needs_rerun = pytest.mark.skipif(
    not _has_rerun(), reason='rerun-sdk not installed (pip install "pyvslam[viz]")'
)


def _rerun_cli() -> str:
    cli = Path(sys.executable).with_name("rerun")
    return str(cli) if cli.exists() else (shutil.which("rerun") or "rerun")


def read_rrd(path: Path) -> dict[str, dict[int | None, int]]:
    """{entity path: {frame (None when static): instances in its last row at that frame}}."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[int | None, int]] = defaultdict(dict)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        frames = batch.column("frame").to_pylist() if "frame" in names else [None] * len(batch)
        data = next((n for n in names if n.endswith((":positions", ":strips"))), None)
        for row, frame in enumerate(frames):
            value = batch.column(data)[row].as_py() if data else None
            out[chunk.entity_path][frame] = len(value) if value is not None else 0
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two short runs of the demo clip recorded to .rrd (unfiltered and GGCM), and a plain run."""
    if not _has_rerun():
        pytest.skip('rerun-sdk not installed (pip install "pyvslam[viz]")')
    base = tmp_path_factory.mktemp("viz")
    runs = {}
    for name, args in (("none", None), ("ggcm", {"th": "0.1"})):  # th=0.1: it initializes
        out, rrd = base / name, base / f"{name}.rrd"
        res = pyvslam.run(
            None, filter=name, filter_args=args, out=out, max_frames=N_FRAMES, rrd=rrd
        )
        runs[name] = (res, out, rrd)
    plain = pyvslam.run(None, out=base / "plain", max_frames=N_FRAMES)
    return base, runs, plain


@needs_rerun
def test_recording_is_valid_and_holds_every_frame(recorded):
    _, runs, _ = recorded
    res, out, rrd = runs["ggcm"]
    verify = subprocess.run(
        [_rerun_cli(), "rrd", "verify", str(rrd)], check=False, capture_output=True
    )
    assert verify.returncode == 0, verify.stderr.decode()[-2000:]
    got = read_rrd(rrd)
    label = res.filter
    base = f"/world/{label}"
    for part in (
        "camera",
        "camera/image",
        "camera/image/keypoints/kept",
        "camera/image/keypoints/dropped",
        "trajectory",
        "keyframes",
        "map",
    ):
        assert f"{base}/{part}" in got, f"{base}/{part} missing from {sorted(got)}"
    for part in ("counts", "ms", "state"):
        assert set(got[f"/plots/{label}/{part}"]) >= set(range(N_FRAMES))
    assert "/world/ground_truth" in got
    kept = got[f"{base}/camera/image/keypoints/kept"]
    dropped = got[f"{base}/camera/image/keypoints/dropped"]
    for rec in res.frames:  # every frame's keypoints, the counts run.json gives
        assert kept[rec["index"]] == rec["kept"]
        assert dropped[rec["index"]] == rec["keypoints"] - rec["kept"]
    assert sum(dropped.values()) > 0  # the GGCM filter dropped some
    posed = sum(r["state"] in ("OK", "RELOCALIZED", "REINITIALIZED") for r in res.frames)
    assert len(got[f"{base}/camera"]) == posed
    map_rows = got[f"{base}/map"]
    assert map_rows[max(k for k in map_rows if k is not None)] == len(
        io.read_ply(out / "map.ply")[0]
    )


@needs_rerun
def test_recording_leaves_the_run_unchanged(recorded):
    _, runs, plain = recorded
    res = runs["none"][0]
    np.testing.assert_array_equal(res.trajectory.T_world_cam, plain.trajectory.T_world_cam)
    assert not (plain.out_dir / "frames.npz").exists()  # only a recorded run writes it


@needs_rerun
def test_frames_npz_matches_run_json(recorded):
    _, runs, _ = recorded
    _, out, _ = runs["ggcm"]
    records = json.loads((out / "run.json").read_text())["frames"]
    with np.load(out / "frames.npz") as npz:
        assert list(npz["index"]) == [r["index"] for r in records]
        assert list(np.diff(npz["kept_offsets"])) == [r["kept"] for r in records]
        assert list(np.diff(npz["dropped_offsets"])) == [
            r["keypoints"] - r["kept"] for r in records
        ]
        fate = npz["kept_fate"]
        assert set(np.unique(fate)) <= {0, 1, 2, 3}
        offsets = npz["kept_offsets"]
        for k, rec in enumerate(records):  # tracked against the map (not initialized here)
            if rec["state"] == "OK" and k > 0 and records[k - 1]["state"] == "OK":
                assert int((fate[offsets[k] : offsets[k + 1]] == 1).sum()) == rec["inliers"]
        assert (fate == 3).sum() > 0  # points triangulated at keyframes
        assert (npz["dropped_class"] >= 0).all()  # the GGCM filter classifies what it drops


@needs_rerun
def test_view_replays_two_runs_side_by_side(recorded, tmp_path):
    _, runs, _ = recorded
    rrd = tmp_path / "view.rrd"
    cmd = [
        sys.executable,
        "-m",
        "pyvslam",
        "view",
        str(runs["none"][1]),
        str(runs["ggcm"][1]),
        "--rrd",
        str(rrd),
        "--no-viewer",
    ]
    done = subprocess.run(
        cmd, check=False, capture_output=True, text=True, cwd=Path(__file__).parents[1]
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{N_FRAMES} frames" in done.stdout
    got = read_rrd(rrd)
    for name in ("none", "ggcm"):
        res, out, _ = runs[name]
        path = f"/world/{res.filter}"
        kept = got[f"{path}/camera/image/keypoints/kept"]
        assert [kept[r["index"]] for r in res.frames] == [r["kept"] for r in res.frames]
        assert len(got[f"{path}/camera"]) == len(res.trajectory)
        assert list(got[f"{path}/map"].values())[-1] == len(io.read_ply(out / "map.ply")[0])
    assert "/world/ground_truth" in got


def test_view_without_rerun_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    with pytest.raises(ConfigError, match=r'pip install "pyvslam\[viz\]"'):
        pyvslam.run(None, write=False, max_frames=2, rrd="unused.rrd")


def test_released_keyframes_hand_their_points_to_the_archive():
    m = Map()
    n = 5
    kps = Keypoints(
        np.zeros((n, 2), np.float32),
        np.ones(n, np.float32),
        np.zeros(n, np.int64),
        np.zeros(n, np.float32),
        np.ones(n, np.float32),
        np.zeros((n, 32), np.uint8),
    )
    ids = m.add_points(
        np.arange(3 * n, dtype=float).reshape(n, 3), np.zeros((n, 32), np.uint8), 0, n_obs=0
    )
    for frame in range(3):  # the first keyframe alone sees points 0, 1; all see 2..4
        seen = ids.copy() if frame == 0 else np.r_[-1, -1, ids[2:]]
        m.add_keyframe(frame, float(frame), np.eye(4), kps, np.zeros((n, 2)), seen)
    m.release_old_keyframes(keep=2)
    assert m.n_points == 3
    assert len(m.surviving_points()) == n  # the two forgotten points are still in the results
    np.testing.assert_array_equal(np.flatnonzero(m.forgotten), [0, 1])
    np.testing.assert_array_equal(m.keyframes[0].archive.point_ids, ids)  # as it saw them
