"""Curation of an AMOS-style webcam archive into a resized, split training store (SPED-style).

Chen et al. (ICRA 2017) built SPED from the AMOS webcam archive: fixed outdoor cameras, one camera
= one place = one class, images from two months (February and August 2014), with unusable frames
removed, about 500 training and 50 validation images per camera, resized to 256x256 for Caffe.
:func:`curate_archive` does that for any archive folder and writes a store in the one format of
:mod:`vprscale.deep.store` (:func:`~vprscale.deep.store.write_store`), which training reads
through :func:`~vprscale.deep.store.read_store`; :func:`curate` is the rule's entry point.

Input layout: ``archive_dir/<camera>/<file>``, one folder per camera (hidden folders skipped; files
at the top level, such as a generator's ``manifest.json``, are ignored), image files named by
capture time ``YYYYMMDD_HHMMSS.jpg`` (AMOS), ``YYYY_MMDD_HHMMx.jpg`` (the TILDE webcams; the last
digit is ignored) or anything else (then the image is *undated*).

Order: cameras in natural order of their folder names (``2`` before ``10``, case-insensitive, the
exact name breaking ties), and that order gives the class indices ``0..C-1`` of the kept cameras;
within a camera, files in the same natural order of their names, which for timestamp names is
capture order. "Earlier" below means earlier in this order.

What is listed: every file of a camera folder except hidden files (``.name``, which includes the
``.x.tmp.jpg`` of an interrupted atomic write), temporary names (``*.tmp.*``, ``*.part``, ...) and
editor backups (``*~``), which are skipped silently; sub-folders of a camera folder are skipped
with a warning. Every listed file either enters the store or is reported in ``removed.csv`` with
one reason. The reasons, checked in this order (the first that applies is the one reported; a bad
file never stops curation):

``not_an_image``
    no image suffix (:func:`vprscale.datasets.index.is_image_file`), e.g. ``notes.txt``.
``month``
    ``months`` is set and the capture month of the file name is not in it; or the name carries no
    capture time and ``keep_undated`` is false. Decided from the name alone, so such files are
    never read.
``undecodable``
    cannot be read, is empty (0 bytes), or OpenCV cannot decode it (garbage bytes); the decoder
    runs after the ``truncated`` check below, so a cut JPEG or PNG is reported as ``truncated``.
``truncated``
    a JPEG (by its magic bytes, whatever the suffix) whose last bytes, after trailing zero padding,
    are not the end-of-image marker ``FF D9``, or a PNG without its ``IEND`` chunk at the end. A cut
    JPEG often still decodes, with a grey bottom, so the marker is checked before decoding; such a
    file is reported ``truncated`` whether or not it would decode. Damage in the middle of a file
    that keeps its end marker is not detected.
``black``
    pitch-black: mean grey level below ``black_max_mean`` AND at least ``black_min_fraction`` of
    the pixels at or below grey level ``black_pixel_level`` (a lens cap, a dead sensor, a dark
    night). Grey levels are OpenCV's BGR->grey on the full-size image, 0-255.
``flat``
    one flat colour: grey standard deviation below ``flat_max_std`` ("no signal" frames of a
    uniform colour). Checked after ``black``, so a black flat frame counts as black.
``duplicate``
    the same frame again (a broken camera repeats its last frame): the mean absolute difference
    of the 16x16 grey thumbnails (INTER_AREA, 0-255) to some earlier kept frame of the same camera
    is at most ``duplicate_max_diff``. Every earlier kept frame is compared, not only the previous
    one, since broken cameras repeat frames months apart. The first is kept.
``too_few``
    every usable image of a camera that is left with fewer than ``min_images`` usable images
    (the camera is dropped and gets no class index).
``over_cap``
    usable images of a kept camera beyond ``max_train_per_camera`` / ``max_val_per_camera``
    (a random subset within each split is kept, see below). They are not written to the store.

Split: per kept camera with ``n`` usable images, ``n_val`` images go to validation and the rest to
training. ``n_val`` is ``val_count`` when that is set (not null), otherwise
``round(val_fraction * n)`` (halves round up); when the requested count or fraction is above zero
and ``n >= 2`` it is at least 1, and it is at most ``n - 1``, so every camera keeps a training
image. ``val_fraction: 0`` (with ``val_count`` null) or ``val_count: 0`` means no validation set.
Which images go where is a random permutation drawn from ``seed`` and the camera's name
(``numpy.random.default_rng([seed, crc32(camera)])``): the same seed gives the same split, and
adding or removing a camera does not change the split of the others. The first ``n_val`` images of
the permutation are validation, the rest training; the caps then keep the first
``max_val_per_camera`` / ``max_train_per_camera`` of each (null = no cap; the paper: 50 / 500).

Store layout written under ``out_dir`` (a rerun first removes ``store.json``, then the old
``images/`` folder and the report files below, so nothing stale stays; nothing else in
``out_dir`` is touched)::

    images/<camera>/<file stem>.jpg   each kept image decoded once, resized to size x size
                                      (plain resize, no aspect preservation, INTER_AREA, as the
                                      paper's Caffe pipeline) and written as JPEG (jpeg_quality),
                                      atomically. Two files of a camera with the same stem
                                      (a.jpg, a.png) become a.jpg and a_png.jpg.
    manifest.csv    image (relative to out_dir), camera, class_index, split (train|val),
                    source (the original path), timestamp (ISO 8601, empty when undated);
                    cameras in class order, files in file order
    classes.csv     class_index, camera, n_train, n_val
    removed.csv     source, camera, reason, detail (human-readable: the measured value and
                    the threshold it failed)
    counts.csv      per listed camera: camera, class_index (empty when dropped), total, kept,
                    train, val, then one column per reason; total = kept + all reasons
    summary.md      totals per reason, cameras kept and dropped, train/val counts, thresholds
    store.json      written LAST: {"kind": "curated", "size", "n_classes", "n_train", "n_val",
                    "conf" (resolved), "archive"}; a folder without it is an incomplete store

When no camera is left, the report files (``removed.csv``, ``counts.csv``, ``summary.md``) are
still written, to show why, but no ``manifest.csv``, ``classes.csv`` or ``store.json``, and
:func:`curate_archive` raises a ``ValueError`` with the counts per reason and the thresholds to
relax.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vprscale.datasets.index import is_image_file
from vprscale.deep.archive import (
    THUMBNAIL_SIZE,
    FileCheck,
    analyse_file,
    list_archive,
    parse_timestamp,
)
from vprscale.deep.store import (
    IMAGES_DIR,
    SPLITS,
    STORE_KIND,
    StoreItem,
    clear_store,
    csv_text,
    write_store,
)
from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, read_json, save_text
from vprscale.log import job_threads, logger

DEFAULT_CURATE_CONF: dict[str, Any] = {
    "size": 256,
    "jpeg_quality": 95,
    "months": [],
    "keep_undated": True,
    "black_max_mean": 10.0,
    "black_pixel_level": 16,
    "black_min_fraction": 0.95,
    "flat_max_std": 2.0,
    "duplicate_max_diff": 0.5,
    "min_images": 10,
    "val_fraction": 0.1,
    "val_count": None,
    "max_train_per_camera": None,
    "max_val_per_camera": None,
    "seed": 0,
}
REASONS = (
    "not_an_image",
    "month",
    "undecodable",
    "truncated",
    "black",
    "flat",
    "duplicate",
    "too_few",
    "over_cap",
)
REMOVED_COLUMNS = ("source", "camera", "reason", "detail")
COUNTS_COLUMNS = ("camera", "class_index", "total", "kept", "train", "val", *REASONS)
REPORT_FILES = ("removed.csv", "counts.csv", "summary.md")

_MONTH = re.compile(r"^(\d{4})-(\d{2})$")


# --------------------------------------------------------------------------------------------
# configuration


def _optional_int(value: Any, key: str, minimum: int) -> int | None:
    return None if value is None else as_int(value, key, minimum=minimum)


def resolve_curate_conf(conf: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``conf`` over :data:`DEFAULT_CURATE_CONF` and validate it.

    Raises ``ValueError`` naming an unknown key or the key of a bad value.
    """
    c = merge_defaults(DEFAULT_CURATE_CONF, conf, "curation")
    c["size"] = as_int(c["size"], "size", minimum=8)
    c["jpeg_quality"] = as_int(c["jpeg_quality"], "jpeg_quality", minimum=1)
    if c["jpeg_quality"] > 100:
        raise ValueError(f"jpeg_quality must lie in [1, 100], got {c['jpeg_quality']}")
    months = c["months"]
    if months is None:
        months = []
    if not isinstance(months, list | tuple):
        raise ValueError(
            f"months must be a list of 'YYYY-MM' strings (empty = all), got {months!r}"
        )
    for month in months:
        match = _MONTH.match(str(month))
        if not isinstance(month, str) or match is None or not 1 <= int(match.group(2)) <= 12:
            raise ValueError(f"months: bad month {month!r}, expected 'YYYY-MM'")
    c["months"] = sorted(set(months))
    if not isinstance(c["keep_undated"], bool):
        raise ValueError(f"keep_undated must be true or false, got {c['keep_undated']!r}")
    c["black_max_mean"] = as_float(c["black_max_mean"], "black_max_mean")
    if not 0.0 <= c["black_max_mean"] <= 255.0:
        raise ValueError(f"black_max_mean must lie in [0, 255], got {c['black_max_mean']}")
    c["black_pixel_level"] = as_int(c["black_pixel_level"], "black_pixel_level", minimum=0)
    if c["black_pixel_level"] > 255:
        raise ValueError(f"black_pixel_level must lie in [0, 255], got {c['black_pixel_level']}")
    c["black_min_fraction"] = as_float(c["black_min_fraction"], "black_min_fraction")
    if not 0.0 <= c["black_min_fraction"] <= 1.0:
        raise ValueError(f"black_min_fraction must lie in [0, 1], got {c['black_min_fraction']}")
    c["flat_max_std"] = as_float(c["flat_max_std"], "flat_max_std")
    if c["flat_max_std"] < 0:
        raise ValueError(f"flat_max_std must be at least 0, got {c['flat_max_std']}")
    if c["duplicate_max_diff"] is not None:
        c["duplicate_max_diff"] = as_float(c["duplicate_max_diff"], "duplicate_max_diff")
        if c["duplicate_max_diff"] < 0:
            raise ValueError(
                f"duplicate_max_diff must be at least 0 (or null: no duplicate check), "
                f"got {c['duplicate_max_diff']}"
            )
    c["min_images"] = as_int(c["min_images"], "min_images", minimum=1)
    c["val_fraction"] = as_float(c["val_fraction"], "val_fraction")
    if not 0.0 <= c["val_fraction"] < 1.0:
        raise ValueError(f"val_fraction must lie in [0, 1), got {c['val_fraction']}")
    c["val_count"] = _optional_int(c["val_count"], "val_count", 0)
    c["max_train_per_camera"] = _optional_int(c["max_train_per_camera"], "max_train_per_camera", 1)
    c["max_val_per_camera"] = _optional_int(c["max_val_per_camera"], "max_val_per_camera", 1)
    c["seed"] = as_int(c["seed"], "seed", minimum=0)
    return c


# --------------------------------------------------------------------------------------------
# split


def n_validation(n: int, conf: dict[str, Any]) -> int:
    """How many of a camera's ``n`` usable images go to validation (before the caps)."""
    if conf["val_count"] is not None:
        wanted, k = conf["val_count"] > 0, conf["val_count"]
    else:
        wanted, k = conf["val_fraction"] > 0, math.floor(conf["val_fraction"] * n + 0.5)
    if not wanted or n < 2:
        return 0
    return min(max(k, 1), n - 1)


def draw_splits(n: int, camera: str, conf: dict[str, Any]) -> list[tuple[str, bool]]:
    """Per usable image of a camera, in file order: its split (``train``/``val``) and whether it
    is within the per-camera caps. Deterministic in ``conf["seed"]`` and ``camera``; see the
    module docstring."""
    rng = np.random.default_rng([conf["seed"], zlib.crc32(camera.encode("utf-8"))])
    order = rng.permutation(n)
    k = n_validation(n, conf)
    caps = {"val": conf["max_val_per_camera"], "train": conf["max_train_per_camera"]}
    drawn: list[tuple[str, bool]] = [("train", True)] * n
    for split, part in (("val", order[:k]), ("train", order[k:])):
        cap = len(part) if caps[split] is None else caps[split]
        for rank, i in enumerate(part):
            drawn[int(i)] = (split, rank < cap)
    return drawn


def assign_splits(n: int, camera: str, conf: dict[str, Any]) -> list[str]:
    """Split label per usable image of a camera, in file order: ``train``, ``val``, or ``""``
    for an image beyond a cap (see :func:`draw_splits`)."""
    return [split if within else "" for split, within in draw_splits(n, camera, conf)]


# --------------------------------------------------------------------------------------------
# curation


@dataclass
class _Entry:
    """One listed file of the archive and what curation decided about it."""

    source: Path
    camera: str
    timestamp: datetime | None
    reason: str | None = None
    detail: str = ""
    split: str = ""
    image: str = ""  # path relative to out_dir when kept


@dataclass
class _Camera:
    name: str
    entries: list[_Entry] = field(default_factory=list)
    class_index: int | None = None

    def count(self, what: str) -> int:
        if what in SPLITS:
            return sum(e.reason is None and e.split == what for e in self.entries)
        return sum(e.reason == what for e in self.entries)


def _write_jpeg(path: Path, bgr: np.ndarray, quality: int) -> None:
    """Write a BGR image atomically as JPEG of the given quality."""
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"cannot encode image for {path}")
    with atomic_path(path) as tmp:
        buf.tofile(tmp)


def _check_paths(archive: Path, out_dir: Path) -> None:
    a, o = archive.resolve(), out_dir.resolve()
    if o == a or o.is_relative_to(a) or a.is_relative_to(o / IMAGES_DIR):
        raise ValueError(
            f"curation output folder {out_dir} must lie outside the webcam archive {archive} "
            "(and the archive outside its images/ folder)"
        )


def _month_reason(entry: _Entry, conf: dict[str, Any]) -> str | None:
    if not conf["months"]:
        return None
    if entry.timestamp is None:
        if conf["keep_undated"]:
            return None
        return "no capture time in the file name and keep_undated is false"
    month = f"{entry.timestamp:%Y-%m}"
    if month in conf["months"]:
        return None
    return f"captured in {month}, not in months {', '.join(conf['months'])}"


def _output_names(entries: Sequence[_Entry]) -> list[str]:
    """Unique ``<stem>.jpg`` names within a camera (``a_png.jpg`` for a second stem ``a``)."""
    used: set[str] = set()
    names = []
    for e in entries:
        stem = e.source.stem
        candidate = f"{stem}.jpg"
        if candidate.lower() in used:
            base = f"{stem}_{e.source.suffix.lstrip('.').lower() or 'img'}"
            candidate, k = f"{base}.jpg", 2
            while candidate.lower() in used:
                candidate, k = f"{base}_{k}.jpg", k + 1
        used.add(candidate.lower())
        names.append(candidate)
    return names


def _curate_camera(
    camera: str,
    files: list[Path],
    conf: dict[str, Any],
    out_dir: Path,
    pool: ThreadPoolExecutor,
) -> _Camera:
    """Check every file of one camera, decide its fate and write its kept images."""
    cam = _Camera(camera)
    to_read: list[_Entry] = []
    for path in files:
        entry = _Entry(path, camera, parse_timestamp(path.name))
        cam.entries.append(entry)
        if not is_image_file(path):
            entry.reason, entry.detail = "not_an_image", f"no image suffix ({path.suffix or '-'})"
            continue
        month = _month_reason(entry, conf)
        if month is not None:
            entry.reason, entry.detail = "month", month
            continue
        to_read.append(entry)

    usable: list[tuple[_Entry, FileCheck]] = []
    thumbnails = np.empty((len(to_read), THUMBNAIL_SIZE, THUMBNAIL_SIZE), dtype=np.float32)
    max_diff = conf["duplicate_max_diff"]
    for entry, result in zip(
        to_read, pool.map(lambda e: analyse_file(e.source, conf), to_read), strict=True
    ):
        if result.reason is not None:
            entry.reason, entry.detail = result.reason, result.detail
            continue
        if max_diff is not None and usable:
            diffs = np.abs(thumbnails[: len(usable)] - result.thumbnail).mean(axis=(1, 2))
            j = int(np.argmin(diffs))
            if diffs[j] <= max_diff:
                entry.reason = "duplicate"
                entry.detail = (
                    f"same frame as {usable[j][0].source.name}: mean 16x16 thumbnail "
                    f"difference {diffs[j]:.3f} <= duplicate_max_diff {max_diff:g}"
                )
                continue
        thumbnails[len(usable)] = result.thumbnail
        usable.append((entry, result))

    if len(usable) < conf["min_images"]:
        for entry, _ in usable:
            entry.reason = "too_few"
            entry.detail = (
                f"camera {camera} has {len(usable)} usable image(s), "
                f"fewer than min_images {conf['min_images']}"
            )
        return cam

    kept: list[tuple[_Entry, FileCheck]] = []
    for (entry, result), (split, within) in zip(
        usable, draw_splits(len(usable), camera, conf), strict=True
    ):
        if within:
            entry.split = split
            kept.append((entry, result))
        else:
            key = f"max_{split}_per_camera"
            entry.reason = "over_cap"
            entry.detail = f"drawn for {split}, beyond {key} {conf[key]}"
    names = _output_names([e for e, _ in kept])
    jobs = []
    for (entry, result), name in zip(kept, names, strict=True):
        entry.image = f"{IMAGES_DIR}/{camera}/{name}"
        jobs.append((out_dir / entry.image, result.image))
    list(pool.map(lambda job: _write_jpeg(job[0], job[1], conf["jpeg_quality"]), jobs))
    return cam


def _reason_totals(cameras: Sequence[_Camera]) -> dict[str, int]:
    return {r: sum(c.count(r) for c in cameras) for r in REASONS}


def _summary(
    archive: Path, cameras: Sequence[_Camera], conf: dict[str, Any], totals: dict[str, int]
) -> str:
    kept = [c for c in cameras if c.class_index is not None]
    n_files = sum(len(c.entries) for c in cameras)
    n_train = sum(c.count("train") for c in kept)
    n_val = sum(c.count("val") for c in kept)
    lines = [
        "# Curated webcam store",
        "",
        f"Archive `{archive}`: {len(cameras)} cameras, {n_files} files.",
        "",
        f"- cameras kept (classes): {len(kept)}; dropped: {len(cameras) - len(kept)}",
        f"- images kept: {n_train + n_val} ({n_train} train, {n_val} val), "
        f"resized to {conf['size']}x{conf['size']}",
        f"- files removed: {sum(totals.values())}",
        "",
        "| reason | files |",
        "|---|---|",
        *(f"| {r} | {totals[r]} |" for r in REASONS),
        "",
        "Thresholds and settings used:",
        "",
        "| key | value |",
        "|---|---|",
        *(f"| {k} | {json.dumps(v)} |" for k, v in conf.items()),
        "",
        "Per camera: `counts.csv`; every removed file with its reason: `removed.csv`.",
        "",
    ]
    return "\n".join(lines)


_RELAX = {
    "too_few": "lower min_images (now {min_images})",
    "month": "widen months (now {months}; [] = every month){undated}",
    "duplicate": "lower duplicate_max_diff (now {duplicate_max_diff}; null switches it off)",
    "black": "lower black_max_mean (now {black_max_mean}) or raise black_min_fraction "
    "(now {black_min_fraction})",
    "flat": "lower flat_max_std (now {flat_max_std})",
}


def generated_cameras(archive: Path, listing: list[tuple[str, list[Path]]]) -> list:
    """``listing`` restricted to the cameras a generated archive's ``manifest.json`` lists
    (``kind: synthetic_webcams``): a camera folder it does not list is another generation's,
    left behind, and never a class (a warning names it); a listed camera without its folder is
    an incomplete archive (``ValueError``). A folder without a generator's manifest (a real
    archive, AMOS) is taken as it is."""
    manifest = archive / "manifest.json"
    if not manifest.is_file():
        return listing
    data = read_json(manifest, "; regenerate the archive")
    if not isinstance(data, dict) or data.get("kind") != "synthetic_webcams":
        return listing
    listed = set(data.get("cameras") or {})
    stale = [camera for camera, _ in listing if camera not in listed]
    if stale:
        logger.warning(
            "%s: %d camera folder(s) that its manifest.json does not list (left by another "
            "generation) are not curated: %s%s",
            archive,
            len(stale),
            ", ".join(stale[:10]),
            " ..." if len(stale) > 10 else "",
        )
    missing = sorted(listed - {camera for camera, _ in listing})
    if missing:
        raise ValueError(
            f"{archive}: manifest.json lists {len(missing)} camera(s) without a folder "
            f"({', '.join(missing[:5])}): the archive is incomplete; regenerate it"
        )
    return [(camera, files) for camera, files in listing if camera in listed]


def curate_archive(
    conf: dict[str, Any],
    archive_dir: str | Path,
    out_dir: str | Path,
    num_workers: int = 1,
) -> dict[str, Any]:
    """Curate the webcam archive ``archive_dir`` into the store ``out_dir``; return a summary.

    ``conf`` is a conf resolved by :func:`resolve_curate_conf` (see the module docstring for
    what each key does); ``num_workers`` threads read, decode, resize and write images (runtime,
    not experiment: it changes no output). Returns the contents of ``store.json`` plus
    ``removed`` (files per reason), ``n_files`` and ``n_cameras_dropped``.

    Raises ``ValueError`` for an archive folder that does not exist or holds no camera folder,
    an ``out_dir`` inside the archive, or when no camera is left (with the counts per reason and
    the thresholds to relax).
    """
    num_workers = as_int(num_workers, "num_workers", minimum=1)
    archive, out_dir = Path(archive_dir), Path(out_dir)
    logger.info("curating webcam archive %s -> %s with config %s", archive, out_dir, conf)
    listing = generated_cameras(archive, list_archive(archive))
    _check_paths(archive, out_dir)
    clear_store(out_dir, also=REPORT_FILES)
    out_dir.mkdir(parents=True, exist_ok=True)

    cameras: list[_Camera] = []
    progress_every = max(1, len(listing) // 10)
    with job_threads(num_workers) as pool:
        for i, (camera, files) in enumerate(listing):
            cam = _curate_camera(camera, files, conf, out_dir, pool)
            cameras.append(cam)
            logger.debug(
                "camera %s: %d files, %d kept, %s",
                camera,
                len(cam.entries),
                cam.count("train") + cam.count("val"),
                ", ".join(f"{r} {n}" for r in REASONS if (n := cam.count(r))),
            )
            if (i + 1) % progress_every == 0 and i + 1 < len(listing):
                logger.info("curation: %d / %d cameras", i + 1, len(listing))

    kept = [c for c in cameras if c.count("train") + c.count("val") > 0]
    for k, cam in enumerate(kept):
        cam.class_index = k
    totals = _reason_totals(cameras)
    n_files = sum(len(c.entries) for c in cameras)

    counts_rows = [
        [
            c.name,
            "" if c.class_index is None else c.class_index,
            len(c.entries),
            c.count("train") + c.count("val"),
            c.count("train"),
            c.count("val"),
            *(c.count(r) for r in REASONS),
        ]
        for c in cameras
    ]
    removed_rows = [
        [str(e.source), e.camera, e.reason, e.detail]
        for c in cameras
        for e in c.entries
        if e.reason is not None
    ]
    # the reports first: when no camera is left they show why (and no store is written)
    save_text(out_dir / "removed.csv", csv_text(REMOVED_COLUMNS, removed_rows))
    save_text(out_dir / "counts.csv", csv_text(COUNTS_COLUMNS, counts_rows))
    save_text(out_dir / "summary.md", _summary(archive, cameras, conf, totals))
    if not kept:
        removed = ", ".join(f"{r} {n}" for r, n in totals.items() if n) or "nothing"
        hints = "; ".join(
            _RELAX[r].format(
                undated="" if conf["keep_undated"] else " or set keep_undated: true",
                **{k: json.dumps(v) for k, v in conf.items()},
            )
            for r in REASONS
            if totals[r] and r in _RELAX
        )
        most = max(cameras, key=lambda c: c.count("too_few"))
        raise ValueError(
            f"no camera left after curation of {archive}: {len(cameras)} cameras, {n_files} "
            f"files; removed per reason: {removed}; the best camera ({most.name}) had "
            f"{most.count('too_few')} usable image(s) for min_images {conf['min_images']}. "
            f"To keep more: {hints or 'check the archive'}. "
            f"Every file's reason: {out_dir / 'removed.csv'}"
        )

    items = [
        StoreItem(
            e.image,
            c.name,
            c.class_index,
            e.split,
            str(e.source),
            "" if e.timestamp is None else e.timestamp.isoformat(),
        )
        for c in kept
        for e in c.entries
        if e.reason is None
    ]
    store = {
        "kind": STORE_KIND,
        "size": conf["size"],
        "n_classes": len(kept),
        "n_train": sum(c.count("train") for c in kept),
        "n_val": sum(c.count("val") for c in kept),
        "conf": conf,
        "archive": str(archive),
    }
    store = write_store(out_dir, items, store)  # manifest.csv, classes.csv, store.json last
    logger.info(
        "curated %s: %d of %d cameras kept, %d train + %d val images at %dx%d; removed %s",
        archive,
        store["n_classes"],
        len(cameras),
        store["n_train"],
        store["n_val"],
        conf["size"],
        conf["size"],
        ", ".join(f"{r} {n}" for r, n in totals.items() if n) or "nothing",
    )
    return {
        **store,
        "removed": totals,
        "n_files": n_files,
        "n_cameras_dropped": len(cameras) - len(kept),
    }


def curate(conf: dict[str, Any], inputs: dict, output: str, threads: int = 1) -> dict[str, Any]:
    """Rule ``curate``: curate one webcam archive into the store that ``output`` names.

    ``conf``: ``curate`` (the conf resolved by :func:`resolve_curate_conf` from the config's
    ``curate:``), ``root`` (the archive folder: ``webcams.<a>.root``, or
    ``resources/webcams/<a>`` for a generated one) and ``fingerprint`` (of a ``root:`` archive's
    files, or None; not read: it only reruns the job when the files change). ``inputs``:
    ``manifest`` (a generated archive's ``manifest.json``, a dependency only) or nothing.
    ``output``: ``results/curated/<a>/store.json``; the store is its folder. ``threads`` worker
    threads (:func:`curate_archive`'s ``num_workers``).
    """
    return curate_archive(conf["curate"], conf["root"], Path(output).parent, num_workers=threads)
