"""Sequence names, aliases, data-root resolution and the ``datasets`` listing."""

from __future__ import annotations

from pathlib import Path

import pytest

from pyvslam.cli import main as cli_main
from pyvslam.datasets import canonical_name, list_registered, resolve_data_root
from pyvslam.datasets.registry import (
    TUM_SEQUENCES,
    format_listing,
    scan,
    sequence_path,
    tum_archive_url,
    tum_folder_name,
)
from pyvslam.errors import DatasetError


@pytest.mark.parametrize(
    "typed",
    [
        "TUM/fre1_room",
        "TUM/fr1_room",
        "TUM/freiburg1_room",
        "TUM/rgbd_dataset_freiburg1_room",
        "tum/FR1_room",
        " TUM/fr1_room/ ",
    ],
)
def test_tum_aliases(typed):
    assert canonical_name(typed) == "TUM/fr1_room"
    assert tum_folder_name(typed) == "rgbd_dataset_freiburg1_room"


def test_other_names():
    assert canonical_name("KITTI/7") == "KITTI/07" == canonical_name("kitti/07")
    assert canonical_name("KITTI/21") == "KITTI/21"
    assert canonical_name("demo") == "demo" == canonical_name("demo/kitti07")
    assert (
        canonical_name("TUM/fre3_long_office_household_sparse")
        == "TUM/fr3_long_office_household_sparse"
    )
    assert canonical_name("TUM/my_own_recording") == "TUM/my_own_recording"
    for bad in ("KITTI/22", "KITTI/abc", "EuRoC/MH_01", "fr1_room"):
        with pytest.raises(DatasetError):
            canonical_name(bad)


def test_registry_lists_every_sequence():
    names = list_registered()
    assert len(names) == len(set(names)) == 9 + 18 + 20 + 22 + 1
    assert sum(len(v) for v in TUM_SEQUENCES.values()) == 47
    for name in (
        "TUM/fr1_room",
        "TUM/fr2_360_hemisphere",
        "TUM/fr2_large_with_loop",
        "TUM/fr3_long_office_household",
        "TUM/fr3_walking_xyz",
        "KITTI/00",
        "KITTI/21",
        "demo",
    ):
        assert name in names
    assert all(canonical_name(n) == n for n in names)


def test_archive_urls():
    assert (
        tum_archive_url("TUM/fre1_room")
        == "https://cvg.cit.tum.de/rgbd/dataset/freiburg1/rgbd_dataset_freiburg1_room.tgz"
    )
    assert (
        tum_archive_url("TUM/fr3_sitting_xyz", "http://mirror.example/tum/")
        == "http://mirror.example/tum/freiburg3/rgbd_dataset_freiburg3_sitting_xyz.tgz"
    )


def test_sequence_paths():
    root = Path("data")
    assert sequence_path("TUM/fre2_desk", root) == root / "TUM" / "rgbd_dataset_freiburg2_desk"
    assert sequence_path("KITTI/7", root) == root / "KITTI" / "sequences" / "07"


def test_resolve_data_root(monkeypatch, tmp_path):
    monkeypatch.delenv("PYVSLAM_DATA", raising=False)
    assert resolve_data_root(None) == Path("data")
    monkeypatch.setenv("PYVSLAM_DATA", str(tmp_path))
    assert resolve_data_root(None) == tmp_path
    assert resolve_data_root("elsewhere") == Path("elsewhere")


def test_scan_shared_data(shared_data):
    found = {i.name: i for i in scan(shared_data) if i.exists}
    assert set(found) == {
        "KITTI/06",
        "KITTI/07",
        "demo",
        "TUM/fr1_rpy",
        "TUM/fr2_desk_sparse",
        "TUM/fr3_long_office_household_sparse",
    }
    assert {n: i.frames for n, i in found.items()} == {
        "KITTI/06": 51,
        "KITTI/07": 160,
        "demo": 100,
        "TUM/fr1_rpy": 300,
        "TUM/fr2_desk_sparse": 20,
        "TUM/fr3_long_office_household_sparse": 17,
    }
    assert not found["TUM/fr2_desk_sparse"].registered and found["KITTI/07"].registered
    # KITTI 07: 160 PNGs of about 0.25 MB each, plus its poses file
    assert 30 < found["KITTI/07"].megabytes < 50


def test_listing_text(tmp_path):
    seq = tmp_path / "TUM" / "rgbd_dataset_freiburg1_desk"
    seq.mkdir(parents=True)
    (seq / "rgb.txt").write_text("# header\n1.0 rgb/a.png\n2.0 rgb/b.png\n")
    text = format_listing(scan(tmp_path), tmp_path)
    lines = text.splitlines()
    assert lines[1] == "present (2):"
    assert lines[2].split()[:3] == ["TUM/fr1_desk", "2", "frames"]
    assert lines[3].split()[:3] == ["demo", "100", "frames"]
    assert "registered but absent: KITTI 22, TUM 46" in lines[4]
    assert "TUM/fr1_room" not in text
    full = format_listing(scan(tmp_path), tmp_path, show_all=True)
    assert "    TUM/fr1_room" in full.splitlines() and "    KITTI/21" in full.splitlines()
    assert "    TUM/fr1_desk" not in full.splitlines()


def test_cli_datasets(shared_data, capsys):
    assert cli_main(["datasets", "--data-root", str(shared_data)]) == 0
    out = capsys.readouterr().out
    assert "present (6):" in out and "TUM/fr3_long_office_household_sparse" in out
    assert "registered but absent: KITTI 20, TUM 46" in out  # fr1_rpy is one of the clips
