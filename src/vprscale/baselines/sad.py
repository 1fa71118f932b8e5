"""The pixel baselines' stages: preprocessing, difference matrices and single-image SAD.

Both SeqSLAMs and SAD start from downsampled, patch-normalised frames and a difference matrix::

    traverse -> OpenSeqSLAM's uint8 images    baselines/{d}/{traverse}/openseqslam_input.npy
    two of them -> its difference matrix      baselines/{d}/{ref}/{query}/openseqslam_difference.npy
    that matrix -> ``seqslam``                matches/{d}/{ref}/{query}/seqslam.npz
    traverse -> 64x32 grey, float z-scores    baselines/{d}/{traverse}/seqslam_input.npy
    two of them -> SAD differences            baselines/{d}/{ref}/{query}/sad_difference.npy
    that matrix -> ``sad`` (similarity -D)    matches/{d}/{ref}/{query}/sad.npz
    that matrix -> ``seqslam_improved``       matches/{d}/{ref}/{query}/seqslam_improved.npz

``seqslam`` is OpenSeqSLAM exactly (:mod:`vprscale.baselines.openseqslam`, whose stages are
there); ``seqslam_improved`` is vprscale's variant (:mod:`vprscale.baselines.seqslam`), which
shares the SAD method's preprocessing and difference matrix (the stages here). In ``topk``
matching mode the ``sad`` method is computed by faiss top-K L1 retrieval straight from the
preprocessed images (no full matrix); SeqSLAM always needs the full matrix.

:func:`write_preprocessed` and :func:`write_difference` are the two steps both pipelines share,
each given its own preprocessing or difference function.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vprscale.baselines import seqslam as sq
from vprscale.datasets.index import load_index
from vprscale.io import save_npy
from vprscale.log import logger
from vprscale.match.matchfile import Matches, match_descriptors, save_matches


def write_preprocessed(
    preprocess: Callable, conf: dict, index_file: str | Path, output: str | Path, threads: int
) -> np.ndarray:
    """``preprocess(paths, conf, num_workers=threads)`` over the frames of one traverse index
    (checked unchanged since it was written), saved to ``output`` as ``(N, h, w)``."""
    index = load_index(index_file)
    paths = index.verify()
    logger.info(
        "preprocessing %d frames of %s/%s with %s", len(paths), index.dataset, index.traverse, conf
    )
    images = preprocess(paths, conf, num_workers=threads)
    flat = [paths[i].name for i in range(len(images)) if np.ptp(images[i]) == 0]
    if flat:
        logger.warning(
            "%s/%s: %d frame(s) are one constant image after preprocessing (black, blank or "
            "1 x 1: they match everything equally): %s",
            index.dataset,
            index.traverse,
            len(flat),
            ", ".join(flat[:10]) + (" ..." if len(flat) > 10 else ""),
        )
    save_npy(output, images)
    return images


def warn_short(n_queries: int, conf: dict, what: str) -> None:
    """Warn when a pair has fewer queries than SeqSLAM's sequence length: its sequence search has
    no whole trajectory to score (OpenSeqSLAM leaves the first and last ds/2 unmatched)."""
    if n_queries < conf["sequence_length"]:
        logger.warning(
            "%s: %d queries, fewer than sequence_length %d: the sequence search has no whole "
            "trajectory, and its numbers say little",
            what,
            n_queries,
            conf["sequence_length"],
        )


def write_difference(
    difference: Callable, conf: dict, inputs: dict, output: str | Path, what: str
) -> np.ndarray:
    """``difference(query, reference, chunk_size=...)`` of two preprocessed traverses, saved."""
    query, reference = np.load(inputs["query"]), np.load(inputs["reference"])
    t0 = time.perf_counter()
    D = difference(query, reference, chunk_size=conf["chunk_size"])
    logger.info("%s %s in %.2f s", what, D.shape, time.perf_counter() - t0)
    save_npy(output, D)
    return D


def seqslam_preprocess(conf: dict, inputs: dict, output: str, threads: int = 1) -> np.ndarray:
    """Rule ``seqslam_preprocess``: downsample and patch-normalise every frame of one traverse;
    write ``(N, h, w)`` float32. conf: ``image_size``, ``patch_size`` (of ``seqslam:``); inputs:
    ``index``; ``threads`` image decoders run in parallel."""
    return write_preprocessed(sq.preprocess_traverse, conf, inputs["index"], output, threads)


def sad_difference(conf: dict, inputs: dict, output: str) -> np.ndarray:
    """Rule ``sad_difference``: the SAD difference matrix ``(Q, R)`` (mean absolute difference
    per pixel, lower = better). conf: ``chunk_size``; inputs: ``query``, ``reference``."""
    return write_difference(sq.difference_matrix, conf, inputs, output, "difference matrix")


def match_sad(conf: dict, inputs: dict, output: str) -> Matches:
    """Rule ``match_sad``: from the difference matrix, or by top-K L1 retrieval in topk mode.

    conf: ``preprocess`` (the frames' ``image_size`` and ``patch_size``, recorded in the match
    file) and ``matching``;
    inputs: ``difference``, or in topk mode ``query`` and ``reference`` (preprocessed frames).
    """
    mconf = conf["matching"]
    meta = {"method": "sad", "params": conf["preprocess"]}
    if mconf["mode"] == "topk":
        query, reference = np.load(inputs["query"]), np.load(inputs["reference"])
        matches = match_descriptors(query, reference, "l1", mconf, meta)
    else:
        D = np.load(inputs["difference"])
        matches = Matches(similarity=sq.sad_similarity(D), meta={**meta, "metric": "l1"})
    save_matches(output, matches)
    return matches
