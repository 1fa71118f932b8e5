"""Encoder speed and memory, and the sequence post-stage on a Nordland-sized matrix.

Encoders run through :func:`vprscale.encoders.encode.encode` (as the workflow's encode_<name>
rules
run them: streaming ``--chunk`` images at a time from an HDF5 feature file) on conv5/conv6 maps
of ``--images`` images (256 x 13 x 13 each, post-ReLU-like random activations). Reported per
encoder: images per second (best of ``--rounds``), and the peak of Python/numpy allocations
(``tracemalloc``) during the stage, against the size of the maps it reads, so that bounded
streaming shows: the peak stays at a few chunks, not the whole traverse. The crosslayer PCA fit
(:func:`vprscale.encoders.encode.fit_encoder`) is timed on its own.

The sequence post-stage (:func:`vprscale.match.sequence.match_sequence`) runs on a ``--seq`` x
``--seq`` similarity matrix (3576 = the Nordland pair), including reading and writing the match
files.

    python bench/bench_encode.py [--images 1000] [--chunk 256] [--rounds 2] [--seq 3576]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from functools import partial
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (the caches' Zstandard filter)
import numpy as np

from vprscale.encoders import get_encoder
from vprscale.encoders.encode import encode, fit_encoder
from vprscale.match.matchfile import Matches, save_matches
from vprscale.match.sequence import match_sequence, sequence_conf


def feature_file(path: Path, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as h5:
        for layer in ("conv5", "conv6"):
            ds = h5.create_dataset(layer, shape=(n, 256, 13, 13), dtype=np.float32)
            for start in range(0, n, 200):
                stop = min(n, start + 200)
                block = rng.standard_normal((stop - start, 256, 13, 13), dtype=np.float32)
                ds[start:stop] = np.maximum(block, 0)


def timed(fn, rounds: int) -> tuple[float, float]:
    """Best wall time over ``rounds`` and the tracemalloc peak (MiB) of the first round."""
    best, peak = float("inf"), 0.0
    for i in range(rounds):
        if i == 0:
            tracemalloc.start()
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
        if i == 0:
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
    return best, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seq", type=int, default=3576)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        feats = tmp / "features.h5"
        feature_file(feats, args.images)
        maps_mib = args.images * 256 * 13 * 13 * 4 / 2**20
        print(f"{args.images} images, conv5 and conv6 256x13x13 float32 ({maps_mib:.0f} MiB per")
        print(f"layer), chunks of {args.chunk} images\n")
        print(f"{'encoder':<12}{'layer':<14}{'dims':>7}{'images/s':>11}{'peak MiB':>10}")
        runs = [
            ("multiscale", "conv5", {}),
            ("multiscale", "conv6", {}),
            ("holistic", "conv5", {}),
            ("holistic", "conv6", {}),
            ("crosslayer", "conv5+conv6", {}),
        ]
        for name, label, extra in runs:
            conf = {**get_encoder(name).default_conf, **extra}
            stage = {"encoder": name, "type": name, "conf": conf, "labels": [label]}
            stage.update(plugin=None, chunk_size=args.chunk)
            state = None
            if get_encoder(name).fitted(conf):
                state = tmp / f"{name}.npz"
                fit = partial(fit_encoder, stage, {"features": feats}, state)
                t, peak = timed(fit, 1)
                print(f"{name + ' fit':<17}{label:<12}{'':>4}{args.images / t:>11.0f}{peak:>10.0f}")
            out = tmp / f"{name}_{label}.h5"
            run = partial(encode, stage, {"features": feats, "state": state}, out)
            t, peak = timed(run, args.rounds)
            with h5py.File(out) as h5:
                dims = h5[label].shape[1]
            print(f"{name:<12}{label:<14}{dims:>7}{args.images / t:>11.0f}{peak:>10.0f}")

        n = args.seq
        rng = np.random.default_rng(1)
        S = (np.eye(n) + rng.standard_normal((n, n))).astype(np.float32)
        src, dst = tmp / "cnn.npz", tmp / "seq.npz"
        save_matches(src, Matches(similarity=S, meta={"method": "cnn"}))
        config = {"seqslam": {}, "matching": {"chunk_size": 1024}}
        t, peak = timed(
            lambda: match_sequence(sequence_conf(config), {"matches": src}, dst, threads=2),
            args.rounds,
        )
        print(
            f"\nsequence post-stage on {n}x{n}: {t:.2f} s (read, search, write), "
            f"peak {peak:.0f} MiB"
        )


if __name__ == "__main__":
    main()
