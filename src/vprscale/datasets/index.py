"""Image lists with a fingerprint: the one source of truth for which frames a traverse has.

Every stage that reads a traverse's images reads them from its index,
``results/index/{dataset}/{traverse}.json``, written by the workflow's ``index_traverse`` rule:

- for a generated dataset the image list is the generator's ``manifest.json`` (frame order);
- for a folder (``root:`` or a download) it is the files of ``root/path`` matching ``pattern``,
  minus hidden files and temporary names (:func:`is_image_file`), in natural order of their file
  names (``Image2`` before ``Image10``, case-insensitive; see :func:`natural_key`).

The index records each file's size and modification time (ns). Their hash, the *fingerprint*,
is what the workflow tracks for ``root:`` folders: it is computed when the DAG is built and handed
to the index rule as a parameter, so Snakemake's params rerun trigger reruns exactly the jobs that
depend on a traverse whose files were edited, added or removed (an edit that keeps the size and
the modification time is not seen: ``touch`` the file to force it). Stages verify before reading
that the files still have the sizes and times of the index, so an image that changes while a run
is under way stops the run instead of mixing old and new frames.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vprscale.io import save_json

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp"}
TEMPORARY_SUFFIXES = {".tmp", ".temp", ".part", ".partial", ".crdownload", ".download", ".swp"}


def natural_key(path: str | Path) -> list:
    """Sort key that orders ``Image2`` before ``Image10`` (case-insensitive)."""
    name = Path(path).name
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def is_image_file(path: Path) -> bool:
    """Whether ``path`` is taken as a frame: an image suffix, not hidden, not a temporary name.

    Hidden files (``.name``, which includes the ``.x.tmp.png`` files of an interrupted atomic
    write), names with a temporary suffix anywhere (``a.tmp.png``, ``a.png.part``) and editor
    backups (``a.png~``) are never frames.
    """
    name = path.name
    if name.startswith(".") or name.endswith("~"):
        return False
    suffixes = [s.lower() for s in path.suffixes]
    if not suffixes or suffixes[-1] not in IMAGE_SUFFIXES:
        return False
    return not any(s in TEMPORARY_SUFFIXES for s in suffixes)


def list_images(folder: Path, pattern: str = "*") -> list[Path]:
    """Image files directly in ``folder`` matching ``pattern``, in natural order of their names."""
    files = [p for p in folder.glob(pattern) if is_image_file(p) and p.is_file()]
    return sorted(files, key=natural_key)


def _stat(path: Path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns


def fingerprint(entries: Iterable[tuple[str, int, int]]) -> str:
    """sha256 (hex, 16 characters) of ``(name, size, mtime_ns)`` entries, in the given order."""
    digest = hashlib.sha256()
    for name, size, mtime in entries:
        digest.update(f"{name}\0{size}\0{mtime}\n".encode())
    return digest.hexdigest()[:16]


def files_fingerprint(paths: Iterable[str | Path]) -> str:
    """Fingerprint of files by path, size and modification time (``missing`` for absent ones)."""
    entries = []
    for p in paths:
        p = Path(p)
        size, mtime = _stat(p) if p.is_file() else (-1, -1)
        entries.append((str(p), size, mtime))
    return fingerprint(entries)


@dataclass
class TraverseIndex:
    """The frames of one traverse: paths relative to ``root``, with sizes and mtimes."""

    dataset: str
    traverse: str
    root: str
    images: list[str]
    sizes: list[int] = field(default_factory=list)
    mtimes_ns: list[int] = field(default_factory=list)
    source: str = "listing"  # "listing" (a folder) or "manifest" (a generated dataset)

    @classmethod
    def from_paths(
        cls, dataset: str, traverse: str, root: Path, paths: Sequence[Path], source: str
    ) -> TraverseIndex:
        stats = [_stat(p) for p in paths]
        return cls(
            dataset=dataset,
            traverse=traverse,
            root=str(root),
            images=[os.path.relpath(p, root) for p in paths],
            sizes=[s for s, _ in stats],
            mtimes_ns=[m for _, m in stats],
            source=source,
        )

    def __len__(self) -> int:
        return len(self.images)

    @property
    def fingerprint(self) -> str:
        return fingerprint(zip(self.images, self.sizes, self.mtimes_ns, strict=True))

    def paths(self) -> list[Path]:
        return [Path(self.root) / rel for rel in self.images]

    def names(self) -> list[str]:
        """File names without suffix (``images-00010``): the keys of alignment by name."""
        return [Path(rel).stem for rel in self.images]

    def verify(self) -> list[Path]:
        """The image paths, after checking that each file still has its indexed size and mtime."""
        paths = self.paths()
        for path, size, mtime in zip(paths, self.sizes, self.mtimes_ns, strict=True):
            if not path.is_file():
                raise FileNotFoundError(
                    f"{path} (frame of {self.dataset}/{self.traverse}) is gone since the traverse "
                    f"was indexed; rerun the workflow so that the index and its dependants update"
                )
            if _stat(path) != (size, mtime):
                raise RuntimeError(
                    f"{path} (frame of {self.dataset}/{self.traverse}) changed since the traverse "
                    f"was indexed (size or modification time); rerun the workflow so that the "
                    f"index and its dependants update"
                )
        return paths

    def to_dict(self) -> dict:
        return {
            "dataset": self.dataset,
            "traverse": self.traverse,
            "root": self.root,
            "source": self.source,
            "n_images": len(self.images),
            "fingerprint": self.fingerprint,
            "images": self.images,
            "sizes": self.sizes,
            "mtimes_ns": self.mtimes_ns,
        }


def save_index(path: str | Path, index: TraverseIndex) -> None:
    save_json(path, index.to_dict())


def load_index(path: str | Path) -> TraverseIndex:
    """Read an index written by :func:`save_index`; an error names the file if it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        index = TraverseIndex(
            dataset=data["dataset"],
            traverse=data["traverse"],
            root=data["root"],
            images=list(data["images"]),
            sizes=list(data["sizes"]),
            mtimes_ns=list(data["mtimes_ns"]),
            source=data.get("source", "listing"),
        )
    except FileNotFoundError:
        raise FileNotFoundError(f"traverse index not found: {path}") from None
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a traverse index ({err!r})") from None
    if not len(index.images) == len(index.sizes) == len(index.mtimes_ns):
        raise ValueError(f"{path}: images, sizes and mtimes_ns differ in length")
    return index
