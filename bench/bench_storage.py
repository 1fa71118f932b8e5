"""HDF5 filters for the feature and descriptor caches: size, write and read time, bit-identity.

Every dataset of a real cache file (a default run's ``results/features/.../amosnet.h5`` and
``results/descriptors/.../multiscale.h5``) is rewritten with each of h5py's built-in lossless
filters (none, lzf, gzip 1/4/6) and Zstandard 1/3/6 (hdf5plugin; the one vprscale.io uses),
each with and without the shuffle filter, and chunk shapes
(``frame``: one frame per chunk; ``rows16``: 16 frames per chunk; ``auto``: h5py's guess),
written ``--batch`` rows at a time as the ``extract_features`` rule writes them. Reported per
variant (best of ``--rounds``; the machine is shared and noisy): the size against the original
file, the write time, the time to read every dataset whole (what ``match_cnn``'s ``none`` rows
and the encoders read of a 150-frame traverse, one ``cnn.encode_chunk`` of 256), and the time to
stream the conv layers 16 frames at a time (an encoder on a long traverse reads its rows in
``encode_chunk`` slices). Every variant is read back and compared bit for bit.

    python bench/bench_storage.py [FILE ...] [--rounds 3] [--batch 25]

Without FILEs: the default run's ``results/features/synthetic/day/amosnet.h5`` and
``results/descriptors/synthetic/day/amosnet/multiscale.h5``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (the caches' Zstandard filter)
import numpy as np

DEFAULT_FILES = (
    "results/features/synthetic/day/amosnet.h5",
    "results/descriptors/synthetic/day/amosnet/multiscale.h5",
)
FILTERS = [
    ("none", None, None),
    ("lzf", "lzf", None),
    ("gzip1", "gzip", 1),
    ("gzip4", "gzip", 4),
    ("gzip6", "gzip", 6),
    ("zstd1", 32015, (1,)),  # Zstandard (hdf5plugin): what vprscale.io uses, level 1 for features
    ("zstd3", 32015, (3,)),
    ("zstd6", 32015, (6,)),  # and level 6 for descriptors
]


def chunks_for(kind: str, shape: tuple[int, ...], itemsize: int = 4):
    """``auto``: h5py's guess; ``frame``: one frame; ``rowsN``: N frames; ``NNk``: the fewest
    frames that make at least NN KiB (all of them if fewer)."""
    if kind == "auto":
        return True
    if kind == "frame":
        rows = 1
    elif kind.startswith("rows"):
        rows = int(kind[4:])
    else:
        row_bytes = int(np.prod(shape[1:])) * itemsize
        rows = -(-int(kind.removesuffix("k")) * 1024 // row_bytes)
    return (max(1, min(rows, shape[0])), *shape[1:])


def write(path: Path, arrays: dict, compression, level, shuffle, chunking, batch) -> None:
    with h5py.File(path, "w", rdcc_nbytes=64 * 2**20) as h5:
        for name, arr in arrays.items():
            kwargs = {}
            if compression is not None or shuffle or chunking != "contiguous":
                kwargs = {
                    "chunks": chunks_for(chunking, arr.shape, arr.dtype.itemsize),
                    "compression": compression,
                    "compression_opts": level,
                    "shuffle": shuffle,
                }
            ds = h5.create_dataset(name, shape=arr.shape, dtype=arr.dtype, **kwargs)
            for start in range(0, len(arr), batch):
                ds[start : start + batch] = arr[start : start + batch]


def read_all(path: Path) -> dict:
    with h5py.File(path, "r") as h5:
        return {name: h5[name][()] for name in h5}


def stream(path: Path, rows: int = 16) -> None:
    with h5py.File(path, "r") as h5:
        for name in h5:
            if h5[name].ndim > 2 or name.startswith("conv"):
                ds = h5[name]
                for start in range(0, len(ds), rows):
                    ds[start : start + rows]


def best(rounds: int, fn, *args) -> float:
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return min(times)


def all_variants() -> list[tuple]:
    variants = [("none", None, None, False, "contiguous")]
    for label, comp, level in FILTERS:
        for shuffle in (False, True):
            for chunking in ("frame", "rows16", "auto"):
                if comp is None and (shuffle or chunking != "frame"):
                    continue  # chunked but unfiltered: once, to show chunking alone
                variants.append((label, comp, level, shuffle, chunking))
    return variants


def parse_variant(text: str) -> tuple:
    """``FILTER[+shuffle][:CHUNKS]``, e.g. ``gzip1:frame``, ``lzf+shuffle:64k``, ``none``."""
    name, _, chunking = text.partition(":")
    name, _, shuffle = name.partition("+")
    label, comp, level = next(f for f in FILTERS if f[0] == name)
    chunking = chunking or ("contiguous" if comp is None and not shuffle else "frame")
    return (label, comp, level, shuffle == "shuffle", chunking)


def bench_file(source: Path, rounds: int, batch: int, tmp: Path, variants: list[tuple]) -> None:
    arrays = read_all(source)
    raw = sum(a.nbytes for a in arrays.values())
    original = source.stat().st_size
    print(f"\n{source}: {', '.join(f'{k} {v.shape}' for k, v in arrays.items())}")
    print(f"{original / 1e6:.1f} MB on disk, {raw / 1e6:.1f} MB of arrays; writes of {batch} rows")
    header = f"{'filter':<9}{'shuffle':<8}{'chunks':<11}{'ratio':>7}{'MB':>7}"
    print(header + f"{'write s':>9}{'read s':>8}{'stream s':>9}{'MB/s read':>10}  identical")
    for label, comp, level, shuffle, chunking in variants:
        out = tmp / f"{label}_{shuffle}_{chunking}.h5"
        t_write = best(rounds, write, out, arrays, comp, level, shuffle, chunking, batch)
        t_read = best(rounds, read_all, out)
        t_stream = best(rounds, stream, out)
        back = read_all(out)
        same = all(
            (back[k].dtype, back[k].shape, back[k].tobytes()) == (v.dtype, v.shape, v.tobytes())
            for k, v in arrays.items()
        )
        size = out.stat().st_size
        print(
            f"{label:<9}{'yes' if shuffle else 'no':<8}{chunking:<11}{size / original:>7.3f}"
            f"{size / 1e6:>7.1f}{t_write:>9.3f}{t_read:>8.3f}{t_stream:>9.3f}"
            f"{raw / 1e6 / t_read:>10.0f}  {same}"
        )
        out.unlink()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", default=list(DEFAULT_FILES))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--batch", type=int, default=25, help="rows per write (cnn.batch_size)")
    ap.add_argument(
        "--variants",
        help="comma-separated FILTER[+shuffle][:CHUNKS], e.g. none,gzip1:frame,lzf+shuffle:64k "
        "(CHUNKS: frame, rowsN, NNk, auto; default: every filter x shuffle x frame/rows16/auto)",
    )
    ap.add_argument("--tmp", help="folder for the rewritten files (default: a temporary one)")
    args = ap.parse_args()
    variants = (
        [parse_variant(v) for v in args.variants.split(",")] if args.variants else all_variants()
    )
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        for file in args.files:
            bench_file(Path(file), args.rounds, args.batch, Path(tmp), variants)


if __name__ == "__main__":
    main()
