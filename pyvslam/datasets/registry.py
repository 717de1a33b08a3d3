"""Sequence names, their aliases, where they live under a data root, and where to fetch them.

A sequence is named ``FAMILY/NAME``. The canonical spellings are ``TUM/fr1_room`` (also accepted:
``TUM/fre1_room``, ``TUM/freiburg1_room``, ``TUM/rgbd_dataset_freiburg1_room``), ``KITTI/07``
(also ``KITTI/7``) and ``demo``. A data root holds the official layouts::

    <root>/TUM/rgbd_dataset_freiburg1_room/rgb.txt
    <root>/KITTI/sequences/07/image_0/, <root>/KITTI/poses/07.txt
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import DatasetError
from .base import read_number_rows

TUM_SEQUENCES: dict[int, tuple[str, ...]] = {
    1: ("360", "desk", "desk2", "floor", "plant", "room", "rpy", "teddy", "xyz"),
    2: (
        "360_hemisphere", "360_kidnap", "coke", "desk", "desk_with_person", "dishes",
        "flowerbouquet", "flowerbouquet_brownbackground", "large_no_loop", "large_with_loop",
        "metallic_sphere", "metallic_sphere2", "pioneer_360", "pioneer_slam", "pioneer_slam2",
        "pioneer_slam3", "rpy", "xyz",
    ),
    3: (
        "cabinet", "large_cabinet", "long_office_household", "nostructure_notexture_far",
        "nostructure_notexture_near_withloop", "nostructure_texture_far",
        "nostructure_texture_near_withloop", "sitting_halfsphere", "sitting_rpy",
        "sitting_static", "sitting_xyz", "structure_notexture_far", "structure_notexture_near",
        "structure_texture_far", "structure_texture_near", "teddy", "walking_halfsphere",
        "walking_rpy", "walking_static", "walking_xyz",
    ),
}  # fmt: skip

KITTI_SEQUENCES = tuple(f"{i:02d}" for i in range(22))
KITTI_WITH_GROUND_TRUTH = tuple(f"{i:02d}" for i in range(11))
DEMO_NAME = "demo"
_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # pyvslam/

TUM_BASE_URL = "https://cvg.cit.tum.de/rgbd/dataset"

# sha256 of official archives, keyed by canonical name. The TUM server publishes no digests and
# none has been recorded from a real download, so this is empty: download() checks the size the
# server announces, and a digest only when one is given (--sha256) or recorded here.
KNOWN_SHA256: dict[str, str] = {}

# "fre1" must be tried before "fr1", and the optional "rgbd_dataset_" prefix before both.
_TUM_ALIAS = re.compile(r"^(?:rgbd_dataset_)?(?:freiburg|fre|fr)([123])_(.+)$", re.IGNORECASE)


def canonical_name(name: str) -> str:
    """The one spelling of a sequence name: ``TUM/fr1_room``, ``KITTI/07`` or ``demo``.

    TUM names that are not registered but follow the alias rules (``TUM/fr3_foo_sparse``) come
    back in canonical form too; any other ``TUM/<folder>`` is kept as the folder name.

    Raises:
        DatasetError: the family is unknown or a KITTI number is outside 00..21.
    """
    text = name.strip().strip("/")
    if text.lower() in (DEMO_NAME, "demo/kitti07"):
        return DEMO_NAME
    family, _, rest = text.partition("/")
    if not rest:
        raise DatasetError(
            f"sequence name {name!r} is not FAMILY/NAME; expected e.g. TUM/fr1_room, KITTI/07 "
            "or demo (see `python -m pyvslam datasets --all`)"
        )
    if family.upper() == "TUM":
        match = _TUM_ALIAS.match(rest)
        if match:
            return f"TUM/fr{match.group(1)}_{match.group(2)}"
        return f"TUM/{rest}"
    if family.upper() == "KITTI":
        if rest.isdigit() and f"{int(rest):02d}" in KITTI_SEQUENCES:
            return f"KITTI/{int(rest):02d}"
        raise DatasetError(f"KITTI sequence {rest!r} is not one of 00..21 (in {name!r})")
    raise DatasetError(
        f"unknown dataset family {family!r} in {name!r}; expected TUM, KITTI or demo"
    )


def list_registered() -> list[str]:
    """Every registered canonical name: TUM fr1/fr2/fr3, KITTI 00..21, then ``demo``."""
    names = [f"TUM/fr{n}_{seq}" for n, seqs in TUM_SEQUENCES.items() for seq in seqs]
    names += [f"KITTI/{seq}" for seq in KITTI_SEQUENCES]
    return names + [DEMO_NAME]


def is_registered(name: str) -> bool:
    return canonical_name(name) in set(list_registered())


def tum_folder_name(name: str) -> str:
    """``TUM/fr1_room`` -> ``rgbd_dataset_freiburg1_room`` (other folders are kept as named)."""
    rest = canonical_name(name).partition("/")[2]
    match = _TUM_ALIAS.match(rest)
    if match:
        return f"rgbd_dataset_freiburg{match.group(1)}_{match.group(2)}"
    return rest


def tum_name_from_folder(folder: str) -> str:
    """A folder name as a name: ``rgbd_dataset_freiburg3_x_sparse`` -> ``TUM/fr3_x_sparse``."""
    return canonical_name(f"TUM/{folder}")


def tum_archive_url(name: str, base_url: str | None = None) -> str:
    """The official archive of a TUM sequence; ``base_url`` replaces the host part for a mirror."""
    folder = tum_folder_name(name)
    match = _TUM_ALIAS.match(folder)
    if not match:
        raise DatasetError(
            f"{name!r} is not a TUM RGB-D freiburg1/2/3 sequence; cannot download it"
        )
    base = (base_url or TUM_BASE_URL).rstrip("/")
    return f"{base}/freiburg{match.group(1)}/{folder}.tgz"


def sequence_path(name: str, data_root: Path) -> Path:
    """The folder a sequence lives in under ``data_root`` (whether or not it exists)."""
    canon = canonical_name(name)
    if canon == DEMO_NAME:
        return demo_path()
    family, _, rest = canon.partition("/")
    if family == "TUM":
        return data_root / "TUM" / tum_folder_name(canon)
    return data_root / "KITTI" / "sequences" / rest


def shipped_path(*parts: str, package_dir: Path = _PACKAGE_DIR) -> Path:
    """A file or folder of the repository's top-level ``data/``, where this install keeps it.

    A wheel carries ``data/demo`` inside the package (``pyvslam/_data/demo``, see setup.py);
    a checkout, plain or editable, has it beside the package (``<repo>/data/demo``).

    Args:
        parts: the path under ``data/``, e.g. ``("demo", "kitti07")``.
        package_dir: the ``pyvslam`` package folder (a test gives another layout).
    Returns:
        The installed path if it exists, else the checkout's (which the caller's error about a
        missing file then names).
    """
    installed = package_dir.joinpath("_data", *parts)
    return installed if installed.exists() else package_dir.parent.joinpath("data", *parts)


def demo_path() -> Path:
    """The demo clip shipped with pyvslam (KITTI 07, 100 frames): ``data/demo/kitti07``."""
    return shipped_path("demo", "kitti07")


def download_command(name: str) -> str:
    return f"python -m pyvslam download {name}"


@dataclass(frozen=True)
class SequenceInfo:
    """One line of ``python -m pyvslam datasets``.

    Attributes:
        name: canonical name.
        path: the folder looked in.
        exists: whether the sequence is there (rgb.txt / image_0 present).
        registered: False for TUM folders found on disk under an unregistered name.
        frames: number of frames (from rgb.txt / times.txt), None when absent or unreadable.
        megabytes: size on disk in MB (10^6 bytes), None when absent.
        problem: why frames could not be counted, else "".
    """

    name: str
    path: Path
    exists: bool
    registered: bool = True
    frames: int | None = None
    megabytes: float | None = None
    problem: str = ""


def scan(data_root: Path) -> list[SequenceInfo]:
    """Every registered sequence, plus unregistered TUM folders found under ``data_root``."""
    infos = [_describe(name, sequence_path(name, data_root), True) for name in list_registered()]
    known = {info.path.name for info in infos if info.name.startswith("TUM/")}
    tum_dir = data_root / "TUM"
    if tum_dir.is_dir():
        for folder in sorted(tum_dir.iterdir()):
            hidden = folder.name.startswith(".")  # e.g. a download being extracted
            if not hidden and folder.name not in known and (folder / "rgb.txt").is_file():
                infos.append(_describe(tum_name_from_folder(folder.name), folder, False))
    return infos


def _describe(name: str, folder: Path, registered: bool) -> SequenceInfo:
    """Count frames and bytes without decoding a single image."""
    index = folder / ("rgb.txt" if name.startswith("TUM/") else "times.txt")
    present = (folder / "image_0").is_dir() if name.startswith("KITTI/") else index.is_file()
    if name == DEMO_NAME:
        index, present = folder / "times.txt", folder.is_dir()
    if not present:
        return SequenceInfo(name, folder, exists=False, registered=registered)
    frames, problem = None, ""
    try:
        frames = len(read_number_rows(index, 1, "rows"))
    except DatasetError as exc:
        problem = str(exc)
    files = [Path(d) / f for d, _, fs in os.walk(folder) for f in fs]
    if name.startswith("KITTI/"):
        files.append(folder.parents[1] / "poses" / f"{folder.name}.txt")
    size = sum(f.stat().st_size for f in files if f.is_file())
    return SequenceInfo(name, folder, True, registered, frames, size / 1e6, problem)


def format_listing(infos: list[SequenceInfo], data_root: Path, show_all: bool = False) -> str:
    """The text of ``python -m pyvslam datasets``: present sequences first, then the absent."""
    present = [i for i in infos if i.exists]
    absent = [i for i in infos if not i.exists]
    lines = [f"data root: {data_root}", f"present ({len(present)}):"]
    labels = [i.name + ("" if i.registered else " (unregistered folder)") for i in present]
    width = max(map(len, labels), default=0)
    for i, label in zip(present, labels):
        frames = f"{i.frames:6d} frames" if i.frames is not None else "     ? frames"
        note = f"  [{i.problem}]" if i.problem else ""
        lines.append(f"  {label:{width}s} {frames} {i.megabytes:9.1f} MB  {i.path}{note}")
    families = sorted({i.name.partition("/")[0] for i in absent})
    counts = ", ".join(f"{f} {sum(i.name.startswith(f + '/') for i in absent)}" for f in families)
    lines.append(
        f"registered but absent: {counts or 'none'} (fetch one with "
        f"`{download_command('NAME')}`" + ("" if show_all else "; --all lists them") + ")"
    )
    if show_all:
        for family in families:
            names = [i.name for i in absent if i.name.startswith(family + "/")]
            lines.append(f"  {family}:")
            lines += [f"    {n}" for n in names]
    return "\n".join(lines)
