"""Explicit, checksummed downloads of benchmark archives into ``resources/``.

Called by the workflow's download rule only (never from a constructor). When a link is dead or
the machine is offline, the error names the file to fetch by hand and the config key that takes
a local folder instead.
"""

from __future__ import annotations

import gzip
import hashlib
import lzma
import shutil
import tarfile
import urllib.error
import urllib.request
import zipfile
import zlib
from pathlib import Path

from vprscale.io import atomic_path, save_json
from vprscale.log import logger

from .registry import DatasetSpec, Download


class DownloadError(RuntimeError):
    """A download failed; the message says what to do by hand."""


class BadArchiveError(DownloadError):
    """An archive is not what it should be: not a zip/tar, corrupt, unsafe, or the wrong layout."""


# What reading a damaged zip or tar raises (a bad CRC is a BadZipFile; a truncated or garbled
# compressed stream an EOFError, zlib/lzma error or tarfile.ReadError).
_CORRUPT = (zipfile.BadZipFile, tarfile.TarError, EOFError, zlib.error, lzma.LZMAError)


def sha256sum(path: str | Path, block: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(block):
            digest.update(chunk)
    return digest.hexdigest()


def _hint(item: Download, dest: Path, config_key: str, manual: str = "") -> str:
    return (
        f"Fetch {item.url} by hand"
        + (f" ({manual})" if manual else "")
        + f" and either place it at {dest} or unpack it and set the config key "
        f"{config_key} to that folder."
    )


def move_aside(path: Path) -> Path:
    """Rename a bad archive to ``<path>.bad`` (replacing an older one) so a rerun fetches it anew.

    The file is kept, never deleted: it may be a copy someone placed by hand.
    """
    bad = path.with_name(path.name + ".bad")
    path.replace(bad)
    return bad


def _moved_aside_error(archives: list[Path], problem: str, hints: list[str]) -> DownloadError:
    """Move ``archives`` aside and return the error that says so, why, and what to do."""
    bad = ", ".join(str(move_aside(archive)) for archive in archives)
    return DownloadError(
        f"{problem}; moved it aside to {bad} (a rerun downloads it again). " + " ".join(hints)
    )


def fetch(
    item: Download, dest_dir: Path, config_key: str, manual: str = "", timeout: float = 60.0
) -> Path:
    """Download ``item`` into ``dest_dir`` (atomically) and verify its checksum if known.

    A file already at the destination (an earlier download, or one placed by hand) is reused;
    if its checksum is wrong it is moved aside to ``<file>.bad``.
    """
    dest = dest_dir / item.filename
    hint = _hint(item, dest, config_key, manual)
    if not dest.exists():
        logger.info("downloading %s -> %s", item.url, dest)
        try:
            with atomic_path(dest) as tmp:
                with (
                    urllib.request.urlopen(item.url, timeout=timeout) as resp,
                    open(tmp, "wb") as fh,
                ):
                    shutil.copyfileobj(resp, fh, length=1 << 20)
        except (urllib.error.URLError, OSError, ValueError) as err:
            raise DownloadError(f"could not download {item.url}: {err}. {hint}") from err
    digest = sha256sum(dest)
    if item.sha256 is None:
        logger.warning(
            "no checksum known for %s; its sha256 is %s (pin it in the registry)",
            item.filename,
            digest,
        )
    elif digest != item.sha256:
        raise _moved_aside_error(
            [dest],
            f"checksum mismatch for {dest}: expected sha256 {item.sha256}, got {digest}",
            [hint],
        )
    return dest


def _what_it_looks_like(path: Path) -> str:
    """A hint for a file that is no archive: empty, or a web page saved in its place."""
    with open(path, "rb") as fh:
        head = fh.read(1024).lstrip().lower()
    if not head:
        return " (the file is empty)"
    if head.startswith((b"<!doctype html", b"<html", b"<?xml")) or b"<html" in head:
        return " (it is an HTML page, e.g. an error or login page saved in place of the archive)"
    return ""


def extract(archive: Path, dest_dir: Path) -> None:
    """Unpack a .zip or .tar(.gz/.bz2/.xz) archive into ``dest_dir``, refusing unsafe paths.

    Raises BadArchiveError when ``archive`` is no zip or tar, is corrupt, or holds unsafe paths.
    """
    dest_dir = dest_dir.resolve()
    try:
        if zipfile.is_zipfile(archive):
            with zipfile.ZipFile(archive) as zf:
                for member in zf.namelist():
                    if not (dest_dir / member).resolve().is_relative_to(dest_dir):
                        raise BadArchiveError(f"{archive} holds an unsafe path {member!r}")
                zf.extractall(dest_dir)
        elif tarfile.is_tarfile(archive):
            with tarfile.open(archive) as tf:
                tf.extractall(dest_dir, filter="data")
        else:
            raise BadArchiveError(
                f"{archive} is not a zip or tar archive{_what_it_looks_like(archive)}"
            )
    except tarfile.FilterError as err:
        raise BadArchiveError(f"{archive} holds an unsafe member: {err}") from err
    except _CORRUPT as err:
        raise BadArchiveError(
            f"{archive} is a corrupt archive ({type(err).__name__}: {err})"
        ) from err
    except OSError as err:
        # gzip's BadGzipFile and bz2's "Invalid data stream" are OSErrors without an errno;
        # those with one (disk full, permissions) are about the destination, not the archive.
        if isinstance(err, gzip.BadGzipFile) or err.errno is None:
            raise BadArchiveError(
                f"{archive} is a corrupt archive ({type(err).__name__}: {err})"
            ) from err
        raise


def _find_layout_root(base: Path, first_traverse: str) -> Path:
    """The folder under ``base`` that holds the traverse folders (archives often nest one)."""
    if (base / first_traverse).is_dir():
        return base
    for candidate in sorted(base.rglob(first_traverse)):
        if candidate.is_dir() and "__MACOSX" not in candidate.parts:
            return candidate.parent
    raise BadArchiveError(f"no folder {first_traverse!r} in it")


def fetch_dataset(name: str, spec: DatasetSpec, dest_dir: str | Path) -> dict:
    """Fetch and unpack a registry dataset into ``dest_dir``; write ``manifest.json`` last.

    After unpacking, the traverse folders are moved directly under ``dest_dir`` so that
    ``dest_dir`` has the registry layout. An archive that is not what it should be (wrong
    checksum, no zip/tar, corrupt, or without the traverse folders) is moved aside to
    ``<file>.bad`` so that a rerun downloads it again, and the error says so.
    """
    dest_dir = Path(dest_dir)
    config_key = f"datasets.{name}.root"
    if not spec.downloads:
        raise DownloadError(
            f"dataset {name!r} ({spec.kind}) has no public download: get {spec.manual or 'it'} "
            f"by hand and set the config key {config_key} to its folder."
        )
    cache = dest_dir / ".download"
    cache.mkdir(parents=True, exist_ok=True)
    unpacked = dest_dir / ".unpacked"
    if unpacked.exists():
        shutil.rmtree(unpacked)
    files, archives, hints = [], [], []
    try:
        for item in spec.downloads:
            archive = fetch(item, cache, config_key, spec.manual)
            hint = _hint(item, archive, config_key, spec.manual)
            try:
                extract(archive, unpacked)
            except BadArchiveError as err:
                # chain the underlying cause (BadZipFile, EOFError...), not our own re-raise
                raise _moved_aside_error([archive], str(err), [hint]) from err.__cause__
            archives.append(archive)
            hints.append(hint)
            files.append({"url": item.url, "file": item.filename, "sha256": sha256sum(archive)})
        traverses = [t.path for t in spec.traverses.values()]
        try:
            layout_root = _find_layout_root(unpacked, traverses[0])
        except BadArchiveError as err:
            what = " + ".join(str(a) for a in archives)
            raise _moved_aside_error(
                archives,
                f"{what} does not have the {spec.kind} layout: {err} (expected the traverse "
                f"folders {', '.join(traverses)})",
                hints,
            ) from None
        for child in layout_root.iterdir():
            target = dest_dir / child.name
            if target.exists():
                shutil.rmtree(target) if target.is_dir() else target.unlink()
            child.replace(target)
    finally:
        if unpacked.exists():
            shutil.rmtree(unpacked)
    manifest = {"kind": spec.kind, "name": name, "downloads": files}
    save_json(dest_dir / "manifest.json", manifest)
    return manifest


def download_dataset(conf: dict, inputs: dict, output: str | Path) -> dict:
    """Rule ``download_dataset``: :func:`fetch_dataset` of a registry dataset into the folder of
    ``output`` (its ``manifest.json``, written last). conf: ``dataset`` (its name) and ``kind``."""
    from .registry import dataset_spec

    return fetch_dataset(conf["dataset"], dataset_spec(conf["kind"]), Path(output).parent)
