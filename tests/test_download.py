"""The TUM downloader end to end against a local http.server on 127.0.0.1 (never a real host)."""

from __future__ import annotations

import hashlib
import io
import tarfile
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np
import pytest

from pyvslam.cli import main as cli_main
from pyvslam.datasets import open_sequence, registry
from pyvslam.datasets.download import download, extract_into_place
from pyvslam.errors import DownloadError

FOLDER = "rgbd_dataset_freiburg1_xyz"
ARCHIVE_PATH = f"/mirror/freiburg1/{FOLDER}.tgz"


def build_archive() -> bytes:
    """A .tgz of a tiny TUM-layout folder: 3 PNGs (640x480, as fr1 expects) and ground truth."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        rgb, gt = ["# timestamp filename"], ["# timestamp tx ty tz qx qy qz qw"]
        rng = np.random.default_rng(0)
        for i in range(3):
            t = 1305031102.0 + 0.1 * i
            ok, png = cv2.imencode(".png", rng.integers(0, 255, (480, 640), dtype=np.uint8))
            assert ok
            add_file(tar, f"{FOLDER}/rgb/{t:.6f}.png", png.tobytes())
            rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
            gt.append(f"{t + 0.001:.4f} {i} 0 0 0 0 0 1")
        add_file(tar, f"{FOLDER}/rgb.txt", ("\n".join(rgb) + "\n").encode())
        add_file(tar, f"{FOLDER}/groundtruth.txt", ("\n".join(gt) + "\n").encode())
    return buf.getvalue()


def add_file(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


ARCHIVE = build_archive()


class Handler(BaseHTTPRequestHandler):
    """Serves ``server.payload`` at ARCHIVE_PATH; honours Range unless ``server.mode`` says."""

    def do_GET(self) -> None:  # the name http.server calls
        server = self.server
        server.requests.append(self.headers.get("Range"))
        if self.path != ARCHIVE_PATH:
            self.send_error(404)
            return
        data, start = server.payload, 0
        rng = self.headers.get("Range")
        if rng and server.mode != "ignore-range":
            start = int(rng.removeprefix("bytes=").rstrip("-"))
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(data) - start))
        self.end_headers()
        body = data[start:]
        if server.mode == "truncate":  # announce everything, send half, hang up
            body = body[: len(body) // 2]
        self.wfile.write(body)
        server.sent += len(body)

    def log_message(self, *args) -> None:  # keep pytest output clean
        pass


@pytest.fixture
def server():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.payload, httpd.mode, httpd.requests, httpd.sent = ARCHIVE, "ok", [], 0
    thread = threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True)
    thread.start()
    httpd.base_url = f"http://127.0.0.1:{httpd.server_address[1]}/mirror"
    yield httpd
    httpd.shutdown()
    httpd.server_close()
    thread.join(timeout=5)


def leftovers(root: Path) -> list[str]:
    return sorted(p.name for p in (root / "TUM").iterdir())


def test_full_download_then_open(tmp_path, server):
    folder = download(
        "TUM/fre1_xyz",
        data_root=tmp_path,
        base_url=server.base_url,
        sha256=hashlib.sha256(ARCHIVE).hexdigest(),
        progress=False,
    )
    assert folder == tmp_path / "TUM" / FOLDER
    assert leftovers(tmp_path) == [FOLDER]  # no .part, no temporary folder
    assert server.requests == [None] and server.sent == len(ARCHIVE)
    seq = open_sequence("TUM/freiburg1_xyz", data_root=tmp_path)
    assert seq.family == "TUM" and len(seq) == 3 and len(seq.ground_truth) == 3
    assert seq.camera.fx == 517.306408 and seq.frame(2).image.shape == (480, 640)
    # a second call finds it complete and does not touch the network
    assert download("TUM/fr1_xyz", data_root=tmp_path, base_url="http://127.0.0.1:9") == folder


def test_resume_from_truncated_part(tmp_path, server):
    (tmp_path / "TUM").mkdir()
    keep = len(ARCHIVE) // 3
    (tmp_path / "TUM" / f"{FOLDER}.tgz.part").write_bytes(ARCHIVE[:keep])
    download(
        "TUM/fr1_xyz",
        data_root=tmp_path,
        base_url=server.base_url,
        sha256=hashlib.sha256(ARCHIVE).hexdigest(),
        progress=False,
    )
    assert server.requests == [f"bytes={keep}-"]
    assert server.sent == len(ARCHIVE) - keep  # only the missing bytes came over
    assert len(open_sequence("TUM/fr1_xyz", data_root=tmp_path)) == 3


def test_server_without_range_support_restarts(tmp_path, server):
    server.mode = "ignore-range"
    (tmp_path / "TUM").mkdir()
    (tmp_path / "TUM" / f"{FOLDER}.tgz.part").write_bytes(b"garbage that is not a prefix")
    download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert server.sent == len(ARCHIVE) and leftovers(tmp_path) == [FOLDER]


def test_interrupted_transfer_keeps_part_and_resumes(tmp_path, server):
    server.mode = "truncate"
    with pytest.raises(DownloadError, match="run the same command again to resume"):
        download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    part = tmp_path / "TUM" / f"{FOLDER}.tgz.part"
    assert leftovers(tmp_path) == [part.name]  # nothing that looks like a sequence
    assert part.read_bytes() == ARCHIVE[: len(ARCHIVE) // 2]
    server.mode = "ok"
    download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert server.requests[-1] == f"bytes={len(ARCHIVE) // 2}-"
    assert leftovers(tmp_path) == [FOLDER]


def test_wrong_checksum_leaves_nothing(tmp_path, server):
    with pytest.raises(DownloadError, match="does not match the expected 0000"):
        download(
            "TUM/fr1_xyz",
            data_root=tmp_path,
            base_url=server.base_url,
            sha256="0" * 64,
            progress=False,
        )
    assert leftovers(tmp_path) == []


def test_known_checksum_table_is_used(tmp_path, server, monkeypatch):
    monkeypatch.setitem(registry.KNOWN_SHA256, "TUM/fr1_xyz", "ab" * 32)
    with pytest.raises(DownloadError, match="sha256"):
        download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert leftovers(tmp_path) == []


def test_part_longer_than_the_file_starts_over(tmp_path, server):
    (tmp_path / "TUM").mkdir()
    (tmp_path / "TUM" / f"{FOLDER}.tgz.part").write_bytes(ARCHIVE + b"extra")
    download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert server.requests == [f"bytes={len(ARCHIVE) + 5}-", None]  # 416, then from scratch
    assert leftovers(tmp_path) == [FOLDER]


def test_corrupt_archive_leaves_nothing(tmp_path, server):
    server.payload = b"this is not a gzip archive" * 10
    with pytest.raises(DownloadError, match="not a valid .tgz archive"):
        download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert leftovers(tmp_path) == []


def test_archive_without_the_folder(tmp_path, server):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        add_file(tar, "something_else/rgb.txt", b"1.0 rgb/a.png\n")
    server.payload = buf.getvalue()
    with pytest.raises(DownloadError, match=f"expected {FOLDER}/rgb.txt inside the archive"):
        download("TUM/fr1_xyz", data_root=tmp_path, base_url=server.base_url, progress=False)
    assert leftovers(tmp_path) == [f"{FOLDER}.tgz.part"]


def test_http_error_and_bad_names(tmp_path, server):
    with pytest.raises(DownloadError, match="HTTP 404"):
        download("TUM/fr2_desk", data_root=tmp_path, base_url=server.base_url, progress=False)
    with pytest.raises(DownloadError, match="not a registered TUM RGB-D sequence"):
        download("TUM/fr3_long_office_household_sparse", data_root=tmp_path)
    with pytest.raises(DownloadError, match="ships with pyvslam"):
        download("demo", data_root=tmp_path)


def test_kitti_gives_instructions(tmp_path):
    with pytest.raises(DownloadError) as info:
        download("KITTI/07", data_root=tmp_path)
    text = str(info.value)
    for needle in (
        "data_odometry_gray.zip",
        "data_odometry_calib.zip",
        "data_odometry_poses.zip",
        f"{tmp_path}/KITTI/sequences/07/image_0/",
        f"{tmp_path}/KITTI/poses/07.txt",
    ):
        assert needle in text


def test_cli_download(tmp_path, server, capsys):
    rc = cli_main(
        [
            "download",
            "TUM/fre1_xyz",
            "--data-root",
            str(tmp_path),
            "--base-url",
            server.base_url,
            "--no-progress",
        ]
    )
    assert rc == 0 and f"ready in {tmp_path / 'TUM' / FOLDER}" in capsys.readouterr().out
    assert cli_main(["download", "KITTI/00", "--data-root", str(tmp_path)]) == 1
    assert "data_odometry_gray.zip" in capsys.readouterr().err


def _archive_with(tmp_path: Path, *bad: tarfile.TarInfo) -> Path:
    """The tiny TUM folder as a .tgz file, with the members ``bad`` added."""
    path = tmp_path / "archive.tgz"
    with (
        tarfile.open(fileobj=io.BytesIO(ARCHIVE), mode="r:gz") as src,
        tarfile.open(path, "w:gz") as tar,
    ):
        for member in src.getmembers():
            tar.addfile(member, src.extractfile(member))
        for info in bad:
            tar.addfile(info, io.BytesIO(b"x" * info.size) if info.isfile() else None)
    return path


def _member(name: str, kind: bytes = tarfile.REGTYPE, link: str = "") -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname, info.size = kind, link, 1 if kind == tarfile.REGTYPE else 0
    return info


def _target(tmp_path: Path) -> Path:
    """Where the archive's folder goes: ``data/<FOLDER>``, its parent made, itself not."""
    (tmp_path / "data").mkdir()
    return tmp_path / "data" / FOLDER


@pytest.fixture(params=["python's filter", "own check"])
def extraction(request, monkeypatch):
    """Both ways of refusing members: Python's ``filter="data"`` (3.11.4 on) and the check made
    where it is missing (Debian 12's 3.11.2)."""
    if request.param == "own check":
        monkeypatch.delattr(tarfile, "data_filter", raising=False)
    elif not hasattr(tarfile, "data_filter"):
        pytest.skip("this Python has no tarfile.data_filter (before 3.11.4)")
    return request.param


def test_a_plain_archive_is_extracted_either_way(tmp_path, extraction):
    target = _target(tmp_path)
    extract_into_place(_archive_with(tmp_path), target)
    assert sorted(p.name for p in (target / "rgb").iterdir()) == [
        "1305031102.000000.png", "1305031102.100000.png", "1305031102.200000.png"
    ]  # fmt: skip
    assert sorted(p.name for p in target.parent.iterdir()) == [FOLDER]


@pytest.mark.parametrize(
    "bad",
    [
        _member(f"{FOLDER}/../../escaped.txt"),
        _member(f"{FOLDER}/link", tarfile.SYMTYPE, "../../escaped.txt"),
        _member(f"{FOLDER}/hard", tarfile.LNKTYPE, "../escaped.txt"),
        _member(f"{FOLDER}/dev", tarfile.CHRTYPE),
    ],
    ids=["dot-dot path", "symlink out", "hard link out", "device"],
)
def test_a_member_outside_the_folder_refuses_the_archive(tmp_path, extraction, bad):
    target = _target(tmp_path)
    archive = _archive_with(tmp_path, bad)
    with pytest.raises(DownloadError, match="not a valid .tgz archive"):
        extract_into_place(archive, target)
    assert not archive.exists() and not (tmp_path / "escaped.txt").exists()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["data"]


def test_an_absolute_member_is_refused_by_the_own_check(tmp_path, monkeypatch):
    """Python's filter strips the leading slash; the check without it refuses the archive."""
    monkeypatch.delattr(tarfile, "data_filter", raising=False)
    target = _target(tmp_path)
    with pytest.raises(DownloadError, match="not a valid .tgz archive"):
        extract_into_place(_archive_with(tmp_path, _member(str(tmp_path / "abs.txt"))), target)
    assert not (tmp_path / "abs.txt").exists()
