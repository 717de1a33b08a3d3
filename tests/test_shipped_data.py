"""The demo clip and the YOLO model are found in a checkout and in an installed layout alike.

The repository keeps them in its top-level ``data/``; a wheel carries them inside the packages
(``pyvslam/_data/demo``, ``semantic_filter/_data/models``). ``.ci/run`` installs a real wheel;
here the installed layout is built by hand, so the lookup is tested without building one.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from pyvslam.datasets.registry import demo_path, shipped_path
from semantic_filter.yolo_onnx import DEFAULT_MODEL, MODEL_NAME, shipped_model

REPO = Path(__file__).resolve().parents[1]


def test_a_checkout_finds_its_data_folder() -> None:
    assert demo_path() == REPO / "data" / "demo" / "kitti07"
    assert len(list((demo_path() / "images").glob("*.jpg"))) == 100
    assert DEFAULT_MODEL == REPO / "data" / "models" / MODEL_NAME
    assert DEFAULT_MODEL.is_file()


def test_the_installed_copy_comes_first_and_the_checkout_second(tmp_path: Path) -> None:
    pyvslam_dir, sf_dir = tmp_path / "site" / "pyvslam", tmp_path / "site" / "semantic_filter"
    (pyvslam_dir / "_data" / "demo" / "kitti07").mkdir(parents=True)
    (sf_dir / "_data" / "models").mkdir(parents=True)
    assert shipped_path("demo", "kitti07", package_dir=pyvslam_dir) == (
        pyvslam_dir / "_data" / "demo" / "kitti07"
    )
    # no model installed: the checkout's path, which a missing-model error then names
    assert shipped_model(sf_dir) == tmp_path / "site" / "data" / "models" / MODEL_NAME
    (sf_dir / "_data" / "models" / MODEL_NAME).write_bytes(b"onnx")
    assert shipped_model(sf_dir) == sf_dir / "_data" / "models" / MODEL_NAME


def _install_by_hand(site: Path) -> None:
    """The packages as a wheel lays them out, the data linked in (not copied: 24 MB)."""
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in ("pyvslam", "semantic_filter"):
        shutil.copytree(REPO / package, site / package, ignore=skip)
    (site / "pyvslam" / "_data").mkdir()
    (site / "pyvslam" / "_data" / "demo").symlink_to(REPO / "data" / "demo")
    (site / "semantic_filter" / "_data").mkdir()
    (site / "semantic_filter" / "_data" / "models").symlink_to(REPO / "data" / "models")


def test_an_installed_layout_outside_the_checkout_finds_both(tmp_path: Path) -> None:
    site = tmp_path.resolve() / "site"  # as the packages see their own __file__
    _install_by_hand(site)
    code = (
        "from pyvslam.datasets.registry import demo_path\n"
        "from semantic_filter.yolo_onnx import DEFAULT_MODEL\n"
        "print(demo_path()); print(DEFAULT_MODEL)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert out == [
        str(site / "pyvslam" / "_data" / "demo" / "kitti07"),
        str(site / "semantic_filter" / "_data" / "models" / MODEL_NAME),
    ]
