"""Step 2 of the bag-of-words: the visual vocabulary, k-means (faiss) on SIFT descriptors sampled
from the reference / training traverses only.

Rule ``bow_vocabulary`` (:func:`bow_vocabulary`); :func:`load_vocabulary` reads its file.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.baselines.bow.sift import DESCRIPTOR_DIM, open_sift
from vprscale.io import save_npz
from vprscale.log import logger

# the merged bow conf's keys that the vocabulary reads
CONF_KEYS = ("vocabulary_size", "max_descriptors", "kmeans_niter", "seed")


def fingerprint(*arrays: np.ndarray) -> str:
    """16 hex digits of the SHA-1 of the arrays' bytes (a vocabulary's or an idf's identity)."""
    digest = hashlib.sha1()
    for a in arrays:
        digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()[:16]


def count_descriptors(files: Sequence[Path]) -> tuple[str, list[tuple[int, int, int]]]:
    """The descriptor kind of the files and ``(file index, frame, count)`` of every frame.

    Raises ``ValueError`` when the files mix RootSIFT and SIFT.
    """
    kinds, sizes = set(), []
    for fi, f in enumerate(files):
        with open_sift(f) as h5:
            kinds.add(str(h5.attrs["descriptor"]))
            for i in range(int(h5.attrs["n_images"])):
                sizes.append((fi, i, h5[str(i)]["descriptors"].shape[0]))
    if len(kinds) > 1:
        raise ValueError(f"descriptor files mix {' and '.join(sorted(kinds))}: {files}")
    return kinds.pop(), sizes


def sample_descriptors(
    files: Sequence[Path], sizes: Sequence[tuple[int, int, int]], chosen: np.ndarray
) -> np.ndarray:
    """The descriptors at the sorted global positions ``chosen`` (over all frames of all files,
    in :func:`count_descriptors` order), as ``(len(chosen), 128)`` float32."""
    n_sample = len(chosen)
    sample = np.empty((n_sample, DESCRIPTOR_DIM), np.float32)
    offsets = np.cumsum([0] + [s[2] for s in sizes])
    filled = 0
    for fi, f in enumerate(files):
        with open_sift(f) as h5:
            for j, (sfi, i, count) in enumerate(sizes):
                if sfi != fi or count == 0:
                    continue
                lo, hi = np.searchsorted(chosen, [offsets[j], offsets[j + 1]])
                if hi > lo:
                    rows = chosen[lo:hi] - offsets[j]
                    desc = np.asarray(h5[str(i)]["descriptors"], dtype=np.float32)
                    sample[filled : filled + hi - lo] = desc[rows]
                    filled += hi - lo
    assert filled == n_sample
    return sample


def kmeans(sample: np.ndarray, k: int, niter: int, seed: int) -> np.ndarray:
    """faiss k-means of ``sample`` from ``seed``: the ``(k, 128)`` float32 centroids."""
    import faiss

    km = faiss.Kmeans(DESCRIPTOR_DIM, k, niter=niter, seed=seed, verbose=False)
    km.train(sample)
    return np.ascontiguousarray(km.centroids, dtype=np.float32)


def bow_vocabulary(
    conf: Mapping[str, Any], inputs: Mapping[str, str | Sequence[str]], output: str
) -> np.ndarray:
    """Rule ``bow_vocabulary``: fit the visual vocabulary on the descriptors of the training
    traverses -> ``output`` (``.npz``, layout in the package docstring).

    ``conf``: :data:`CONF_KEYS` of the merged bow conf (``vocabulary_size``, ``max_descriptors``,
    ``kmeans_niter``, ``seed``). ``inputs``: ``sift``, the reference traverse's descriptor file
    (or a list of training traverses' files). Pass only reference / training traverses: the
    vocabulary is a fitted quantity and must never see a query traverse.

    At most ``max_descriptors`` descriptors are used, drawn without replacement from all
    descriptors of all files with ``numpy.random.default_rng(seed)``; faiss k-means runs
    ``kmeans_niter`` iterations from ``seed`` (:func:`kmeans`). The same files, conf and seed
    give the same vocabulary (on one machine: faiss' BLAS may round differently elsewhere).

    Returns:
        The ``(vocabulary_size, 128)`` float32 centroids (also written to ``output``).

    Raises:
        ValueError: when the files hold fewer descriptors than ``vocabulary_size`` (naming both
            numbers and the files), or mix RootSIFT and SIFT.
    """
    sift = inputs["sift"]
    files = [Path(sift)] if isinstance(sift, str | Path) else [Path(f) for f in sift]
    if not files:
        raise ValueError("bow_vocabulary needs at least one descriptor file")
    k, seed = conf["vocabulary_size"], conf["seed"]
    logger.info(
        "vocabulary of %d words from %s (seed %d, max %d descriptors, %d k-means iterations)",
        k,
        ", ".join(map(str, files)),
        seed,
        conf["max_descriptors"],
        conf["kmeans_niter"],
    )
    t0 = time.perf_counter()
    kind, sizes = count_descriptors(files)
    total = sum(s[2] for s in sizes)
    if total < k:
        raise ValueError(
            f"too few descriptors for the vocabulary: {total} descriptors in "
            f"{', '.join(map(str, files))}, but vocabulary_size is {k} (need at least {k})"
        )
    n_sample = min(total, conf["max_descriptors"])
    if n_sample < k:
        raise ValueError(
            f"max_descriptors {n_sample} is smaller than vocabulary_size {k} "
            f"({total} descriptors available in {', '.join(map(str, files))})"
        )
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(total, size=n_sample, replace=False))
    sample = sample_descriptors(files, sizes, chosen)
    centroids = kmeans(sample, k, conf["kmeans_niter"], seed)
    meta = {
        "descriptor": kind,
        "vocabulary_size": k,
        "seed": seed,
        "kmeans_niter": conf["kmeans_niter"],
        "n_descriptors": int(n_sample),
        "n_available": int(total),
        "files": [str(f) for f in files],
        "fingerprint": fingerprint(centroids),
    }
    save_npz(output, centroids=centroids, meta=np.array(json.dumps(meta)))
    logger.info(
        "vocabulary of %d words from %d of %d descriptors in %.1f s -> %s",
        k,
        n_sample,
        total,
        time.perf_counter() - t0,
        output,
    )
    return centroids


def load_vocabulary(path: str | Path) -> tuple[np.ndarray, dict]:
    """``(centroids (K, 128) float32, meta)`` of a vocabulary file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"vocabulary file not found: {path}")
    with np.load(path) as data:
        if "centroids" not in data.files:
            raise ValueError(f"{path}: not a vocabulary file (no 'centroids')")
        return np.asarray(data["centroids"], np.float32), json.loads(str(data["meta"]))
