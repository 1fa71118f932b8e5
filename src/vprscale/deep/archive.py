"""Reading an AMOS-style webcam archive (one folder per camera): its listing, the timestamps in
its file names, and the per-file checks of curation (:mod:`vprscale.deep.curate`).

A file is read, checked and resized once: :func:`analyse_file` returns a :class:`FileCheck` with
a removal reason (``undecodable``, ``truncated``, ``black``, ``flat``) or the image resized to
the store's size and a 16 x 16 grey thumbnail (for the duplicate check). It never raises.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vprscale.datasets.index import TEMPORARY_SUFFIXES, natural_key
from vprscale.log import logger

THUMBNAIL_SIZE = 16

_TIMESTAMP_PATTERNS = (
    # AMOS: 20140203_143604
    re.compile(r"^(\d{4})(\d{2})(\d{2})_(\d{2})(\d{2})(\d{2})$"),
    # TILDE webcams: 2012_0104_09400 (the trailing digit is not part of the time)
    re.compile(r"^(\d{4})_(\d{2})(\d{2})_(\d{2})(\d{2})\d$"),
)
_JPEG_MAGIC = b"\xff\xd8\xff"
_JPEG_EOI = b"\xff\xd9"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"


# --------------------------------------------------------------------------------------------
# listing


def parse_timestamp(name: str) -> datetime | None:
    """Capture time from a file name (with or without suffix), or ``None`` when it has none.

    ``20140203_143604`` (AMOS) and ``2012_0104_09400`` (TILDE webcams: 2012-01-04 09:40) are
    recognised; a name that matches a pattern but is no valid date (month 13) is undated.
    """
    stem = Path(name).name.split(".")[0]
    for pattern in _TIMESTAMP_PATTERNS:
        match = pattern.match(stem)
        if match is None:
            continue
        parts = [int(p) for p in match.groups()]
        try:
            return datetime(*parts)
        except ValueError:
            return None
    return None


def _sort_key(name: str) -> tuple[list, str]:
    return natural_key(name), name


def _skipped(path: Path) -> bool:
    """Hidden files, temporary names and editor backups: never listed, never reported."""
    name = path.name
    if name.startswith(".") or name.endswith("~"):
        return True
    return any(s.lower() in TEMPORARY_SUFFIXES for s in path.suffixes)


def list_archive(archive_dir: str | Path) -> list[tuple[str, list[Path]]]:
    """``(camera, files)`` per camera folder of ``archive_dir``, both in the documented order.

    ``files`` are every file of the folder except hidden and temporary ones (non-image files
    included: curation reports them). Raises ``ValueError`` naming the folder if it does not
    exist or holds no camera folder.
    """
    archive = Path(archive_dir)
    if not archive.is_dir():
        raise ValueError(f"webcam archive folder {archive} does not exist (or is not a folder)")
    cameras = sorted(
        (p for p in archive.iterdir() if p.is_dir() and not p.name.startswith(".")),
        key=lambda p: _sort_key(p.name),
    )
    if not cameras:
        raise ValueError(
            f"webcam archive folder {archive} holds no camera folders "
            "(expected one sub-folder of images per camera)"
        )
    listing = []
    for cam in cameras:
        files = []
        for path in sorted(cam.iterdir(), key=lambda p: _sort_key(p.name)):
            if _skipped(path):
                logger.debug("skipping hidden or temporary file %s", path)
            elif path.is_dir():
                logger.warning("skipping folder %s inside camera folder %s", path.name, cam)
            elif path.is_file():
                files.append(path)
        listing.append((cam.name, files))
    return listing


# --------------------------------------------------------------------------------------------
# per-file checks


@dataclass
class FileCheck:
    """What the analysis of one file found: a removal reason, or the resized image."""

    reason: str | None = None
    detail: str = ""
    image: np.ndarray | None = None  # BGR, size x size
    thumbnail: np.ndarray | None = None  # 16 x 16 grey float32


def check_structure(data: bytes) -> tuple[str, str] | None:
    """``(reason, detail)`` if the bytes are empty or a visibly cut JPEG/PNG, else ``None``."""
    if not data:
        return "undecodable", "empty file (0 bytes)"
    end = data.rstrip(b"\x00")
    if data.startswith(_JPEG_MAGIC) and not end.endswith(_JPEG_EOI):
        return "truncated", (
            f"JPEG without the end-of-image marker FF D9 at its end ({len(data)} bytes, "
            f"ends with {end[-4:].hex(' ')}): cut short"
        )
    if data.startswith(_PNG_MAGIC) and not end.endswith(_PNG_IEND):
        return "truncated", f"PNG without the IEND chunk at its end ({len(data)} bytes): cut short"
    return None


def analyse_file(path: Path, conf: dict[str, Any]) -> FileCheck:
    """Read, check and resize one image file; never raises (a failure is a removal reason)."""
    try:
        data = path.read_bytes()
    except OSError as err:
        return FileCheck("undecodable", f"cannot read the file: {err}")
    structural = check_structure(data)
    if structural is not None:
        return FileCheck(*structural)
    try:
        bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    except Exception as err:  # OpenCV raises cv2.error on some malformed headers
        return FileCheck("undecodable", f"OpenCV cannot decode it: {err}")
    if bgr is None or bgr.size == 0:
        return FileCheck(
            "undecodable",
            f"OpenCV cannot decode it ({len(data)} bytes starting with {data[:4].hex(' ')})",
        )
    try:
        return _assess(bgr, conf)
    except Exception as err:  # e.g. out of memory on an absurdly large image
        return FileCheck("undecodable", f"cannot process the decoded image {bgr.shape}: {err}")


def _assess(bgr: np.ndarray, conf: dict[str, Any]) -> FileCheck:
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    mean, std = (float(v[0][0]) for v in cv2.meanStdDev(grey))
    dark = float(np.count_nonzero(grey <= conf["black_pixel_level"])) / grey.size
    if mean < conf["black_max_mean"] and dark >= conf["black_min_fraction"]:
        return FileCheck(
            "black",
            f"pitch-black: mean grey {mean:.2f} < black_max_mean {conf['black_max_mean']:g} and "
            f"{100 * dark:.1f}% of pixels <= black_pixel_level {conf['black_pixel_level']} "
            f"(black_min_fraction {conf['black_min_fraction']:g})",
        )
    if std < conf["flat_max_std"]:
        return FileCheck(
            "flat",
            f"one flat colour: grey std {std:.2f} < flat_max_std {conf['flat_max_std']:g} "
            f"(mean grey {mean:.1f})",
        )
    thumbnail = cv2.resize(
        grey, (THUMBNAIL_SIZE, THUMBNAIL_SIZE), interpolation=cv2.INTER_AREA
    ).astype(np.float32)
    size = conf["size"]
    image = cv2.resize(bgr, (size, size), interpolation=cv2.INTER_AREA)
    return FileCheck(image=image, thumbnail=thumbnail)
