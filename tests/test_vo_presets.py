"""Named config presets: lookup by name or path, the error for an unknown name, and the
realtime preset's accuracy on the KITTI 07 clip."""

from __future__ import annotations

import pytest

import pyvslam
from pyvslam.api import resolve_config
from pyvslam.config import VOConfig, load_yaml, override
from pyvslam.configs import PRESETS_DIR, load_config_source, preset_names
from pyvslam.datasets import open_sequence
from pyvslam.errors import ConfigError


def test_realtime_is_a_shipped_preset():
    assert "realtime" in preset_names()
    assert (PRESETS_DIR / "realtime.yaml").is_file()


def test_preset_name_resolves_to_its_file():
    cfg = resolve_config("realtime")
    assert cfg == override(VOConfig(), load_yaml(PRESETS_DIR / "realtime.yaml"))
    assert cfg.features.n_features < VOConfig().features.n_features


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ConfigError, match="unknown config preset 'fastest'.*realtime"):
        resolve_config("fastest")


def test_a_path_is_never_taken_for_a_preset(tmp_path, monkeypatch):
    (tmp_path / "mine.yaml").write_text("features:\n  n_features: 777\n")
    monkeypatch.chdir(tmp_path)
    assert resolve_config("mine.yaml").features.n_features == 777
    assert resolve_config(tmp_path / "mine.yaml").features.n_features == 777
    with pytest.raises(ConfigError, match="not found"):
        load_config_source("./realtime.yaml")  # a path, even though the name exists


def test_cli_run_accepts_a_preset_name(monkeypatch):
    from pyvslam import api
    from pyvslam.cli import build_parser

    seen = {}

    def fake_run(*args, **kwargs):
        seen.update(kwargs)
        raise ConfigError("stop here")

    monkeypatch.setattr(api, "run", fake_run)
    args = build_parser().parse_args(
        ["run", "--config", "realtime", "--set", "backend.iterations=4"]
    )
    with pytest.raises(ConfigError, match="stop here"):
        args.func(args)
    expected = dict(load_config_source("realtime"))
    assert resolve_config(seen["config"]) == override(
        VOConfig(), {**expected, "backend.iterations": 4}
    )


@pytest.mark.slow
def test_realtime_preset_keeps_kitti07_accurate(shared_data):
    from pyvslam.datasets import open_sequence
    from pyvslam.evaluation import evaluate
    from pyvslam.odometry import VisualOdometry

    seq = open_sequence("KITTI/07", data_root=shared_data)
    vo = VisualOdometry(seq.camera, resolve_config("realtime"))
    for i in range(len(seq)):
        vo.process(seq.frame(i))
    ate = evaluate(vo.trajectory(), seq.ground_truth, align="sim3")
    assert len(vo.trajectory()) >= 0.95 * len(seq)
    assert ate.rmse <= 0.5  # default config: 0.231 m; ORB-SLAM3: 0.313 m


@pytest.mark.slow
def test_bundle_adjustment_every_second_keyframe(shared_data):
    from pyvslam.datasets import open_sequence
    from pyvslam.odometry import VisualOdometry

    seq = open_sequence("KITTI/07", data_root=shared_data)
    # Windows not deferred, so a keyframe's "ba" time is its own window's (a deferred one is
    # written into the map at a later frame, which then counts the wait).
    vo = VisualOdometry(
        seq.camera, resolve_config({"backend.every_keyframes": 2, "backend.deferred_s": 0})
    )
    results = [vo.process(seq.frame(i)) for i in range(60)]
    tracked_kfs = [r for r in results if r.is_keyframe and r.timings_ms["track"] > 0]
    with_ba = [r for r in tracked_kfs if r.timings_ms["ba"] > 0]
    assert len(tracked_kfs) >= 6
    # Initialization leaves two keyframes (an even count), so the first tracked keyframe gets
    # a BA, the next one none, and so on (no reinitialization on this stretch).
    assert vo.counts["reinitializations"] == 0
    assert len(with_ba) == (len(tracked_kfs) + 1) // 2


def test_realtime_vga_preset_tracks_a_synthetic_640x480_sweep(tmp_path):
    from pyvslam.datasets.synth import render
    from pyvslam.evaluation import evaluate

    assert "realtime_vga" in preset_names()
    folder = render(tmp_path / "sweep", preset="sweep", frames=60, seed=0)
    result = pyvslam.run(str(folder), config="realtime_vga", write=False)
    gt = open_sequence(str(folder)).ground_truth
    ate = evaluate(result.trajectory, gt, align="sim3")
    assert len(result.trajectory) >= 0.9 * 60
    assert ate.rmse < 0.01 * gt.path_length()
