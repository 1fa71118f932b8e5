"""File helpers: atomic writes and image reading with clear errors."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it into place only if the block succeeds.

    An interrupted or failing writer therefore never leaves a file at ``path`` that a later run
    could take as complete. The temporary name keeps the suffix so that libraries choosing a
    format from it (numpy, OpenCV) still do. The file gets the mode a plain ``open`` would
    give it (``0666`` less the umask), not the temporary file's private ``0600``, so others can
    read ``results/`` on a shared machine.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # a writer may have replaced the file: set the mode on what is there
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _umask() -> int:
    """The process's umask: read from /proc on Linux (setting it to read it back would race with
    files other threads create meanwhile), else by setting and restoring it."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write one array atomically as ``.npy``."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array)


def save_npz(path: str | os.PathLike, **arrays: Any) -> None:
    """Write arrays atomically as an uncompressed ``.npz``."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def save_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` atomically as indented JSON."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")


def read_json(path: str | os.PathLike, hint: str = "") -> Any:
    """The JSON value in ``path``; a file that is not JSON is a ``ValueError`` naming it, with
    ``hint`` (what to do) after the parser's message."""
    try:
        return json.loads(Path(path).read_text())
    except ValueError as err:
        raise ValueError(f"{path}: not valid JSON ({err}){hint}") from None


def save_text(path: str | os.PathLike, text: str) -> None:
    """Write text atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def read_image(path: str | os.PathLike, grayscale: bool = False) -> np.ndarray:
    """Read an image as uint8 (H, W, 3) RGB or (H, W) gray; raise naming the file if unreadable."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")
    data = np.fromfile(path, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
    image = cv2.imdecode(data, flag) if data.size else None
    if image is None:
        raise ValueError(
            f"cannot decode image file {path}: not a readable image (corrupt or truncated?)"
        )
    if not grayscale:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB (H, W, 3) or gray (H, W) uint8 image at ``quality`` (1-100)."""
    import cv2

    arr = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", arr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an RGB (H, W, 3) or gray (H, W) uint8 image atomically; format from the suffix."""
    import cv2

    path = Path(path)
    arr = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(path.suffix, arr)
    if not ok:
        raise ValueError(f"cannot encode image for {path}")
    with atomic_path(path) as tmp:
        buf.tofile(tmp)


GENERATED_RECORD = ".generated.json"  # the sub-folders the last generation wrote (hidden)


def clear_generated(out_dir: str | os.PathLike, folders: list[str], listed_key: str) -> None:
    """Before a generator writes into ``out_dir``: remove its old output so nothing stale stays.

    Removes ``manifest.json`` first (so an interrupted regeneration is never taken as complete),
    then the sub-folders in ``folders`` (those about to be written), those that the old
    manifest listed under ``listed_key`` (traverses, cameras) and those that
    :data:`GENERATED_RECORD` lists: the record of the last generation, which this call then
    rewrites with ``folders``. The record matters because Snakemake deletes a job's outputs
    (the manifest) before a rerun: without it a regeneration with other cameras left the old
    ones beside the new, and curation took them as classes. Anything else in ``out_dir`` is
    left alone: only what a generator wrote is deleted.
    """
    import shutil

    out_dir = Path(out_dir)
    manifest, record = out_dir / "manifest.json", out_dir / GENERATED_RECORD
    old: list[str] = []
    for path, read in ((manifest, lambda d: d.get(listed_key, {})), (record, lambda d: d)):
        if not path.is_file():
            continue
        try:
            old += [str(name) for name in read(json.loads(path.read_text()))]
        except (ValueError, AttributeError, TypeError):
            pass
    manifest.unlink(missing_ok=True)
    for name in dict.fromkeys([*folders, *old]):
        target = out_dir / name
        if name and "/" not in name and not name.startswith(".") and target.is_dir():
            shutil.rmtree(target)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_text(record, json.dumps(list(folders)))


# The HDF5 array caches (features, descriptors) are stored with lossless compression: Zstandard
# (HDF5 filter 32015, registered by the hdf5plugin package, which h5py_filters() imports), no
# shuffle filter, in chunks of whole frames of at least H5_CHUNK_BYTES. A reader gets the same
# arrays bit for bit. Measured on a default run's files (bench/bench_storage.py; 2 shared cores,
# best of 3, a 40 MB feature file and a 23 MB multiscale file):
#   feature file     gzip 1: 0.424 of its size, write 1.2 s, read 0.26-0.38 s
#                    zstd 1: 0.399, write 0.29-0.36 s, read 0.10-0.12 s (uncompressed: 0.03 s)
#   multiscale       gzip 1: 0.413, write 0.53 s, read 0.17 s
#                    zstd 1: 0.505, write 0.14 s; zstd 6: 0.384, write 0.51 s, read 0.06-0.08 s
# Every feature file is read about five times (three encoders, the cross-layer fit, the cnn
# rows of raw layers) and every reference descriptor file by each of its pairs' match jobs, so
# the decoder's speed is paid over and over: zstd reads about 3x faster than deflate at the same
# size. Features use level 1 (higher levels save 1-2% at 2-3x the write time); descriptors level
# 6, where multiscale's sparser maxima gain 25% over level 1. The shuffle filter makes these
# post-ReLU arrays (about half exact zeros) larger (gzip 1 + shuffle: 0.49-0.67). A frame is
# never split, so a reader of frame ranges decodes only the chunks it reads. Files written by
# vprscale need the filter to be read elsewhere: `import hdf5plugin` before h5py opens them.
H5_ZSTD_FILTER = 32015
H5_FEATURE_LEVEL = 1
H5_DESCRIPTOR_LEVEL = 6
H5_CHUNK_BYTES = 64 * 2**10


def h5py_filters():
    """``h5py``, with the compression filters of the array caches registered (hdf5plugin)."""
    import h5py
    import hdf5plugin  # noqa: F401  (registers the Zstandard filter with HDF5)

    return h5py


def h5_compression(level: int) -> dict:
    """The ``create_dataset`` keywords of Zstandard at ``level`` (1 .. 22), no shuffle."""
    return {"compression": H5_ZSTD_FILTER, "compression_opts": (int(level),), "shuffle": False}


def h5_array_options(shape: tuple[int, ...], dtype: Any, level: int = H5_FEATURE_LEVEL) -> dict:
    """``h5py`` ``create_dataset`` keywords for an ``(N, ...)`` array of N frames in an array
    cache: Zstandard at ``level`` (:data:`H5_FEATURE_LEVEL` for features,
    :data:`H5_DESCRIPTOR_LEVEL` for descriptors) in chunks of whole frames, the fewest that make
    :data:`H5_CHUNK_BYTES` (all N if fewer); none for an empty array (HDF5 chunks none)."""
    shape = tuple(int(n) for n in shape)
    if not shape or 0 in shape:
        return {}
    row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(dtype).itemsize
    rows = max(1, min(shape[0], -(-H5_CHUNK_BYTES // row_bytes)))
    return {"chunks": (rows, *shape[1:]), **h5_compression(level)}


class DamagedFileError(OSError):
    """A results file that exists but cannot be read: damaged or incomplete."""


def damaged(path: str | os.PathLike, what: str, err: BaseException) -> DamagedFileError:
    """The error for ``path`` (a ``what``) that cannot be read: it names the file, the first
    line of the reader's own message, and what to do (rebuild it with its rule)."""
    reason = (str(err).strip().splitlines() or [""])[0]
    return DamagedFileError(
        f"{path}: cannot read this {what} ({type(err).__name__}: {reason}); the file is damaged "
        f"or incomplete: rebuild it with `snakemake --cores all --force {path}` (or delete it "
        "and rerun)"
    )


def open_h5(path: str | os.PathLike, what: str):
    """``h5py.File(path, "r")``, with :func:`damaged`'s error for a file that exists but cannot
    be opened (a truncated or overwritten HDF5 file gives h5py's low-level error otherwise)."""
    h5py = h5py_filters()

    try:
        return h5py.File(path, "r")
    except OSError as err:
        if not Path(path).is_file():
            raise FileNotFoundError(f"{what} not found: {path}") from None
        raise damaged(path, what, err) from None


def load_torch(path: str | os.PathLike, what: str) -> Any:
    """``torch.load`` on CPU with weights only, with :func:`damaged`'s error for a file that
    cannot be unpickled (truncated, or not a torch file)."""
    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} not found: {path}") from None
    except Exception as err:  # torch raises RuntimeError, UnpicklingError, EOFError, ...
        raise damaged(path, what, err) from None
