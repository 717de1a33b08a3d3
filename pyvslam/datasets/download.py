"""Fetch a TUM RGB-D archive from the dataset authors' server (the only network code in pyvslam).

The download goes to ``<root>/TUM/<folder>.tgz.part`` and resumes from it (HTTP Range) when
run again; the size is checked against Content-Length and the sha256 against a given digest
(``--sha256``) or a recorded one (``registry.KNOWN_SHA256``, which holds none yet); the archive
is extracted into a temporary folder beside the target and renamed into
place, so a half-done download never looks like a complete sequence.
KITTI's archives are large and behind a registration page: :func:`download` explains how to get
them instead.
"""

from __future__ import annotations

import hashlib
import http.client
import logging
import os
import shutil
import sys
import tarfile
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from tqdm import tqdm

from ..errors import DownloadError
from ..io import make_temp_dir, make_writable_dir
from . import resolve_data_root
from .registry import (
    DEMO_NAME,
    KNOWN_SHA256,
    canonical_name,
    list_registered,
    sequence_path,
    tum_archive_url,
)

log = logging.getLogger(__name__)

CHUNK = 1 << 16  # bytes per read
TIMEOUT_S = 60.0
KITTI_PAGE = "https://www.cvlibs.net/datasets/kitti/eval_odometry.php"
KITTI_BASE_URL = "https://s3.eu-central-1.amazonaws.com/avg-kitti"


def download(
    name: str,
    data_root: str | Path | None = None,
    base_url: str | None = None,
    sha256: str | None = None,
    progress: bool = True,
) -> Path:
    """Download and unpack a TUM RGB-D sequence into ``<root>/TUM/``.

    Args:
        name: a TUM sequence name in any accepted spelling (``TUM/fre1_room``).
        data_root: see :func:`pyvslam.datasets.resolve_data_root`.
        base_url: a mirror; ``freiburgN/<folder>.tgz`` is appended as on the official server.
        sha256: expected hex digest of the archive (default: the known one, if recorded).
        progress: show a tqdm progress bar.

    Returns:
        The sequence folder (returned at once if it is already complete).

    Raises:
        DownloadError: KITTI (with instructions), an unknown name, a network failure (the
            partial file is kept for resuming), a size or checksum mismatch, a bad archive.
    """
    canon = canonical_name(name)
    root = resolve_data_root(data_root)
    if canon == DEMO_NAME:
        raise DownloadError(
            "the demo clip ships with pyvslam (data/demo/kitti07); nothing to download"
        )
    if canon.startswith("KITTI/"):
        raise DownloadError(kitti_instructions(canon, root))
    if canon not in set(list_registered()):
        raise DownloadError(
            f"{name!r} is not a registered TUM RGB-D sequence; see "
            "`python -m pyvslam datasets --all` for the names"
        )
    url = tum_archive_url(canon, check_base_url(base_url))
    expected = check_sha256(sha256) or KNOWN_SHA256.get(canon)
    target = sequence_path(canon, root)
    if (target / "rgb.txt").is_file():
        log.info("%s is already in %s", canon, target)
        return target
    make_writable_dir(target.parent, DownloadError, "the download folder")
    part = target.parent / f"{target.name}.tgz.part"
    log.info("downloading %s to %s", url, part)
    fetch(url, part, progress=progress)
    if expected:
        verify_sha256(part, expected)
    else:
        log.warning(
            "%s: no sha256 is known for this archive (pass --sha256 to check one); "
            "only its size was checked",
            url,
        )
    extract_into_place(part, target)
    part.unlink()
    log.info("%s is ready in %s", canon, target)
    return target


def check_base_url(base_url: str | None) -> str | None:
    """``base_url`` if it is an http(s) or file URL with a place in it, else DownloadError."""
    if base_url is None:
        return None
    parts = urllib.parse.urlsplit(base_url)
    if parts.scheme not in ("http", "https", "file") or not (parts.netloc or parts.path):
        raise DownloadError(
            f"--base-url {base_url!r} is not a URL; expected http(s)://host/path of a mirror "
            "laid out like https://cvg.cit.tum.de/rgbd/dataset"
        )
    return base_url


def check_sha256(sha256: str | None) -> str | None:
    """``sha256`` as 64 lower-case hex digits, else DownloadError."""
    if sha256 is None:
        return None
    text = sha256.strip().lower()
    if len(text) != 64 or any(c not in "0123456789abcdef" for c in text):
        raise DownloadError(f"--sha256 {sha256!r} is not a sha256 digest (64 hex digits)")
    return text


def kitti_instructions(name: str, root: Path) -> str:
    """The message that says how to fetch and lay out the KITTI odometry archives by hand."""
    seq = name.partition("/")[2]
    archives = ", ".join(
        f"{KITTI_BASE_URL}/{a}"
        for a in ("data_odometry_gray.zip", "data_odometry_calib.zip", "data_odometry_poses.zip")
    )
    kitti = root / "KITTI"
    return (
        f"{name} is not downloaded automatically (data_odometry_gray.zip is about 22 GB and the "
        f"KITTI licence asks you to register at {KITTI_PAGE}). Download {archives}; each unzips "
        f"to a top-level dataset/ folder: run `unzip -n <archive> -d {root}` for all three, then "
        f"move {root / 'dataset'}/sequences and {root / 'dataset'}/poses into {kitti}/, so that "
        f"{kitti}/sequences/{seq}/image_0/, {kitti}/sequences/{seq}/calib.txt, "
        f"{kitti}/sequences/{seq}/times.txt and (for 00-10) {kitti}/poses/{seq}.txt exist"
    )


def fetch(url: str, part: Path, progress: bool = True, _retry: bool = True) -> None:
    """Download ``url`` into ``part``, resuming from its current size, and check the size.

    Raises:
        DownloadError: HTTP or network failure, or fewer/more bytes than announced. A short
            file is kept so that running again resumes it; an oversized one is removed.
    """
    offset = part.stat().st_size if part.is_file() else 0
    headers = {"User-Agent": "pyvslam-downloader"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        response = urllib.request.urlopen(
            urllib.request.Request(url, headers=headers), timeout=TIMEOUT_S
        )
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and offset and _retry:  # the .part is not a prefix we can resume
            log.warning("%s: server refused to resume from byte %d; starting over", url, offset)
            part.unlink()
            return fetch(url, part, progress, _retry=False)
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise DownloadError(
            f"{url}: {reason}; check the network, or pass --base-url for a mirror"
        ) from None
    with response:
        resumed = offset > 0 and response.status == 206
        if not resumed:
            offset = 0
        total = _total_size(response, offset)
        _stream(response, part, "ab" if resumed else "wb", offset, total, progress, url)
    _check_size(url, part, total)


def _total_size(response: http.client.HTTPResponse, offset: int) -> int | None:
    """The whole file's size from Content-Range (resumed) or Content-Length, if announced."""
    content_range = response.headers.get("Content-Range", "")
    if "/" in content_range and content_range.rsplit("/", 1)[1].strip().isdigit():
        return int(content_range.rsplit("/", 1)[1])
    length = response.headers.get("Content-Length")
    return offset + int(length) if length and length.strip().isdigit() else None


def _stream(
    response, part: Path, mode: str, offset: int, total: int | None, progress: bool, url: str
) -> None:
    bar = tqdm(
        total=total,
        initial=offset,
        unit="B",
        unit_scale=True,
        unit_divisor=1024,
        desc=part.name.removesuffix(".part"),
        disable=not progress,
        mininterval=0.1 if sys.stderr.isatty() else 1.0,  # a log file: one redraw a second
    )
    try:
        with open(part, mode) as out, bar:
            while chunk := response.read(CHUNK):
                out.write(chunk)
                bar.update(len(chunk))
    except (http.client.IncompleteRead, OSError) as exc:
        size = part.stat().st_size if part.is_file() else 0
        raise DownloadError(
            f"{url}: transfer interrupted after {size} of {total or '?'} bytes ({exc}); "
            f"the partial file {part} is kept: run the same command again to resume"
        ) from None


def _check_size(url: str, part: Path, total: int | None) -> None:
    size = part.stat().st_size
    if total is None:
        log.warning("%s: the server did not announce a size; got %d bytes unchecked", url, size)
    elif size < total:
        raise DownloadError(
            f"{url}: got {size} of {total} bytes; the partial file {part} is kept: "
            "run the same command again to resume"
        )
    elif size > total:
        part.unlink()
        raise DownloadError(
            f"{url}: got {size} bytes, more than the announced {total}; removed "
            f"{part}, run the command again"
        )


def verify_sha256(path: Path, expected: str) -> None:
    """Raise DownloadError (and remove ``path``) unless its sha256 is ``expected``."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            digest.update(block)
    if digest.hexdigest().lower() != expected.strip().lower():
        path.unlink()
        raise DownloadError(
            f"{path}: sha256 {digest.hexdigest()} does not match the expected "
            f"{expected.strip().lower()}; removed it, run the command again"
        )


def extract_into_place(archive: Path, target: Path) -> None:
    """Unpack ``archive`` beside ``target`` and rename its ``target.name`` folder into place.

    Raises:
        DownloadError: the archive is corrupt (it is removed), holds no ``<name>/rgb.txt``,
            or an incomplete ``target`` is in the way.
    """
    if target.exists():
        raise DownloadError(f"{target} exists but holds no rgb.txt; remove it and run again")
    tmp = make_temp_dir(target.parent, prefix=f".{target.name}.", suffix=".extracting")
    try:
        try:
            with tarfile.open(archive, "r:*") as tar:
                _extract_safely(tar, tmp)
        except (tarfile.TarError, EOFError, OSError) as exc:
            archive.unlink()
            raise DownloadError(
                f"{archive}: not a valid .tgz archive ({exc}); removed it, run the command again"
            ) from None
        source = tmp / target.name
        if not (source / "rgb.txt").is_file():
            raise DownloadError(f"{archive}: expected {target.name}/rgb.txt inside the archive")
        os.replace(source, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _extract_safely(tar: tarfile.TarFile, dest: Path) -> None:
    """Extract every member into ``dest``, refusing any that would land or link outside it.

    Python's own check (``filter="data"``) exists from 3.11.4 on; before it (Debian 12's 3.11.2)
    the same rules are checked here: no absolute or ``..`` path, no link pointing out of
    ``dest``, no device or pipe. A refused member raises ``tarfile.TarError``, as the filter does.
    """
    if hasattr(tarfile, "data_filter"):
        tar.extractall(dest, filter="data")
        return
    root = dest.resolve()
    for member in tar.getmembers():
        where = (root / member.name).resolve()
        if member.issym():
            points_to = (where.parent / member.linkname).resolve()
        elif member.islnk():
            points_to = (root / member.linkname).resolve()
        else:
            points_to = where
        inside = all(path == root or root in path.parents for path in (where, points_to))
        if not inside or member.isdev() or Path(member.name).is_absolute():
            raise tarfile.TarError(f"{member.name!r} would be written outside {dest}")
    tar.extractall(dest)  # every member checked above
