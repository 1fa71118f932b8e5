"""The curated store: the one format that curation and the fractal generator write and training
reads (:func:`write_store`, :func:`read_store`).

Layout of a store folder::

    images/<camera>/<file>.jpg   the images, already at the store's size x size
    manifest.csv    MANIFEST_COLUMNS: image (relative to the folder), camera, class_index, split
                    (train|val), source (where the image came from), timestamp (ISO 8601, or
                    empty); classes in index order
    classes.csv     CLASSES_COLUMNS: class_index, camera, n_train, n_val
    store.json      written LAST: {"kind": "curated", "size", "n_classes", "n_train", "n_val",
                    ...the writer's own keys, "content": sha256 of the manifest and of every
                    image's bytes}; a folder without it is an incomplete store

``content`` makes ``store.json`` (the one file a training job reads the store through) change
whenever any stored image does, so a re-curated archive with an edited image retrains what was
trained on it, even when the manifest is the same.

A writer may put other files beside these (curation's reports, the fractals' ``ifs.json``);
:func:`clear_store` removes an earlier store (``store.json`` first) before a writer starts.
"""

from __future__ import annotations

import csv
import hashlib
import io
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import astuple, dataclass, field
from pathlib import Path
from typing import Any

from vprscale.defaults import as_int
from vprscale.io import read_json, save_json, save_text

STORE_FILE = "store.json"
MANIFEST_FILE = "manifest.csv"
CLASSES_FILE = "classes.csv"
IMAGES_DIR = "images"
STORE_KIND = "curated"
SPLITS = ("train", "val")
MANIFEST_COLUMNS = ("image", "camera", "class_index", "split", "source", "timestamp")
CLASSES_COLUMNS = ("class_index", "camera", "n_train", "n_val")


@dataclass(frozen=True)
class StoreItem:
    """One manifest row; ``image`` is relative to the store folder (fields in column order)."""

    image: str
    camera: str
    class_index: int
    split: str
    source: str
    timestamp: str = ""


@dataclass(frozen=True)
class CuratedStore:
    """A curated store read back by :func:`read_store` (every row already checked)."""

    root: Path
    size: int
    n_classes: int
    cameras: list[str]  # per class index
    rows: tuple[StoreItem, ...] = field(repr=False, default=())
    meta: dict = field(repr=False, default_factory=dict)  # store.json

    def split(self, name: str) -> list[StoreItem]:
        """The rows of split ``name`` (``train`` or ``val``), in manifest order."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {name!r}")
        return [r for r in self.rows if r.split == name]

    def items(self, split: str) -> list[tuple[Path, int]]:
        """``(image path, class index)`` of ``split``, manifest order."""
        return [(self.root / r.image, r.class_index) for r in self.split(split)]

    def summary(self) -> dict:
        """What identifies the store's content for a resume check (and for config.yaml)."""
        return {
            "path": str(self.root),
            "size": self.size,
            "n_classes": self.n_classes,
            "n_train": sum(r.split == "train" for r in self.rows),
            "n_val": sum(r.split == "val" for r in self.rows),
        }


# --------------------------------------------------------------------------------------------
# writing


def csv_text(columns: Iterable[str], rows: Iterable[Iterable[Any]]) -> str:
    """A CSV table as text: the header, then the rows (``\\n`` line ends)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return buf.getvalue()


def clear_store(out_dir: str | Path, also: Sequence[str] = ()) -> None:
    """Remove an earlier store in ``out_dir``: ``store.json`` first (so an interrupted removal
    leaves no complete-looking store), then ``images/``, the tables and the files ``also``."""
    out_dir = Path(out_dir)
    (out_dir / STORE_FILE).unlink(missing_ok=True)
    if (out_dir / IMAGES_DIR).is_dir():
        shutil.rmtree(out_dir / IMAGES_DIR)
    for name in (MANIFEST_FILE, CLASSES_FILE, *also):
        (out_dir / name).unlink(missing_ok=True)


def _class_rows(items: Sequence[StoreItem], n_classes: int) -> list[list[Any]]:
    cameras: list[str | None] = [None] * n_classes
    counts = [{"train": 0, "val": 0} for _ in range(n_classes)]
    for item in items:
        if not 0 <= item.class_index < n_classes or item.split not in SPLITS:
            raise ValueError(f"store item {item}: class or split outside the store")
        if cameras[item.class_index] not in (None, item.camera):
            raise ValueError(
                f"store item {item}: class {item.class_index} is {cameras[item.class_index]!r}"
            )
        cameras[item.class_index] = item.camera
        counts[item.class_index][item.split] += 1
    empty = [k for k, c in enumerate(cameras) if c is None]
    if empty:
        raise ValueError(f"store classes without images: {empty}")
    return [[k, cameras[k], c["train"], c["val"]] for k, c in enumerate(counts)]


def write_store(out_dir: str | Path, items: Sequence[StoreItem], meta: Mapping[str, Any]) -> dict:
    """Write ``manifest.csv`` (``items``, in their order) and ``classes.csv`` (one row per class,
    its camera and split counts, from ``items``), then ``store.json`` = ``meta`` as given, LAST.

    ``meta`` is ``store.json`` but its ``content`` (:func:`content_fingerprint`, added last; its
    key order is the file's): ``kind`` must be :data:`STORE_KIND` and ``n_classes``,
    ``n_train``, ``n_val`` must be those of ``items``, whose images are written already. Returns
    what ``store.json`` holds.
    """
    out_dir = Path(out_dir)
    if meta.get("kind") != STORE_KIND:
        raise ValueError(f"store.json kind must be {STORE_KIND!r}, got {meta.get('kind')!r}")
    classes = _class_rows(items, int(meta["n_classes"]))
    for split in SPLITS:
        n = sum(item.split == split for item in items)
        if meta[f"n_{split}"] != n:
            raise ValueError(f"store.json says n_{split} {meta[f'n_{split}']}, the items {n}")
    manifest = csv_text(MANIFEST_COLUMNS, map(astuple, items))
    save_text(out_dir / MANIFEST_FILE, manifest)
    save_text(out_dir / CLASSES_FILE, csv_text(CLASSES_COLUMNS, classes))
    written = {**meta, "content": content_fingerprint(out_dir, manifest, items)}
    save_json(out_dir / STORE_FILE, written)
    return written


def content_fingerprint(out_dir: Path, manifest: str, items: Sequence[StoreItem]) -> str:
    """sha256 of the manifest's text and of each item's image bytes, in manifest order."""
    digest = hashlib.sha256(manifest.encode())
    for item in items:
        path = out_dir / item.image
        try:
            data = path.read_bytes()
        except OSError as err:
            raise ValueError(f"store item {item.image}: cannot read {path}: {err}") from None
        digest.update(len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()


# --------------------------------------------------------------------------------------------
# reading


def _read_csv(path: Path, columns: Sequence[str]) -> list[tuple[int, dict[str, str]]]:
    """Rows of a store CSV with their line numbers; raises if missing or the header differs."""
    if not path.is_file():
        raise ValueError(f"curated store file {path} is missing")
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != tuple(columns):
            raise ValueError(
                f"{path}: header {reader.fieldnames} is not the expected {list(columns)}"
            )
        return [(reader.line_num, row) for row in reader]


def _row_int(where: str, row: dict[str, str], key: str) -> int:
    value = row.get(key)
    try:
        return int(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key} {value!r} is not an integer") from None


def read_store(store_dir: str | Path) -> CuratedStore:
    """Read the curated store in ``store_dir`` and check every row.

    Raises ``ValueError`` if ``store.json`` is absent (an incomplete or interrupted write, or not
    a store at all) or not a curated store's, or a row of ``manifest.csv`` / ``classes.csv`` is
    bad (class index out of range or not the camera of that class, split not train/val, image
    file missing), naming the file and the line; and if the counts disagree with ``store.json``.
    """
    root = Path(store_dir)
    store_file = root / STORE_FILE
    if not store_file.is_file():
        raise ValueError(
            f"{root} is incomplete or not a curated store: no {STORE_FILE} "
            "(curation did not finish there; rerun it)"
        )
    meta = read_json(store_file, "; rerun curation")
    if not isinstance(meta, dict) or meta.get("kind") != STORE_KIND:
        raise ValueError(f"{store_file} is not a curated store's (kind != {STORE_KIND!r})")
    try:
        size = as_int(meta["size"], "size", minimum=1)
        n_classes = as_int(meta["n_classes"], "n_classes", minimum=1)
    except (KeyError, ValueError) as err:
        raise ValueError(f"{store_file}: bad or missing size / n_classes ({err})") from None

    classes_file = root / CLASSES_FILE
    cameras: list[str] = []
    for line, row in _read_csv(classes_file, CLASSES_COLUMNS):
        where = f"{classes_file}: row at line {line}"
        index = _row_int(where, row, "class_index")
        if index != len(cameras):
            raise ValueError(f"{where}: class_index {index}, expected {len(cameras)}")
        cameras.append(row["camera"])
    if len(cameras) != n_classes:
        raise ValueError(
            f"{classes_file} lists {len(cameras)} classes, {store_file} says n_classes {n_classes}"
        )

    manifest = root / MANIFEST_FILE
    rows = []
    for line, row in _read_csv(manifest, MANIFEST_COLUMNS):
        where = f"{manifest}: row at line {line} ({row.get('image')})"
        if None in row or any(row.get(c) is None for c in MANIFEST_COLUMNS):
            raise ValueError(f"{where}: expected {len(MANIFEST_COLUMNS)} fields")
        image = Path(row["image"])
        if not row["image"] or image.is_absolute() or ".." in image.parts:
            raise ValueError(f"{where}: image {row['image']!r} is not a path inside the store")
        index = _row_int(where, row, "class_index")
        if not 0 <= index < n_classes:
            raise ValueError(f"{where}: class_index {index} outside 0..{n_classes - 1}")
        if row["camera"] != cameras[index]:
            raise ValueError(
                f"{where}: camera {row['camera']!r} is not class {index} ({cameras[index]!r})"
            )
        if row["split"] not in SPLITS:
            raise ValueError(f"{where}: split {row['split']!r} is not one of {', '.join(SPLITS)}")
        if not (root / image).is_file():
            raise ValueError(f"{where}: image file {root / image} does not exist")
        rows.append(
            StoreItem(
                row["image"], row["camera"], index, row["split"], row["source"], row["timestamp"]
            )
        )
    for split in SPLITS:
        n = sum(r.split == split for r in rows)
        if meta.get(f"n_{split}") != n:
            raise ValueError(
                f"{manifest} has {n} {split} rows, {store_file} says n_{split} "
                f"{meta.get(f'n_{split}')}"
            )
    return CuratedStore(root, size, n_classes, cameras, tuple(rows), meta)


# --------------------------------------------------------------------------------------------
# subsets (the scaling study)


def subset_cameras(store: CuratedStore, n_cameras: int, seed: int = 0) -> list[str]:
    """The first ``n_cameras`` cameras of a seeded permutation of ``store``'s classes: a smaller
    count's cameras are always among a larger count's (nested subsets), in class order."""
    import numpy as np

    n = as_int(n_cameras, "n_cameras", minimum=1)
    if n > store.n_classes:
        raise ValueError(
            f"a subset of {n} cameras of {store.root}, which has {store.n_classes} classes"
        )
    order = np.random.default_rng([seed, 1024]).permutation(store.n_classes)[:n]
    return [store.cameras[k] for k in sorted(int(k) for k in order)]


def write_subset_store(
    store: CuratedStore, cameras: Sequence[str], out_dir: str | Path, extra: Mapping | None = None
) -> dict:
    """A store of ``cameras`` of ``store`` only (their train and val images, classes re-indexed
    in class order), its images hard-linked from ``store`` (copied where links fail); written
    like every store, ``store.json`` last. Returns what ``store.json`` holds."""
    out_dir = Path(out_dir)
    keep = set(cameras)
    missing = sorted(keep - set(store.cameras))
    if missing:
        raise ValueError(f"{store.root} has no camera {', '.join(missing)}")
    clear_store(out_dir)
    new_index = {c: k for k, c in enumerate(c for c in store.cameras if c in keep)}
    items = []
    for row in store.rows:
        if row.camera not in keep:
            continue
        target = out_dir / row.image
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            target.unlink(missing_ok=True)
            target.hardlink_to(store.root / row.image)
        except OSError:
            shutil.copyfile(store.root / row.image, target)
        items.append(
            StoreItem(
                row.image, row.camera, new_index[row.camera], row.split, row.source, row.timestamp
            )
        )
    meta = {
        "kind": STORE_KIND,
        "size": store.size,
        "n_classes": len(new_index),
        "n_train": sum(i.split == "train" for i in items),
        "n_val": sum(i.split == "val" for i in items),
        "subset_of": str(store.root),
        **(extra or {}),
    }
    return write_store(out_dir, items, meta)
