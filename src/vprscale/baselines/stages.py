"""Workflow stages of the classical baselines: SeqSLAM (two variants) and single-image SAD.

``seqslam`` is OpenSeqSLAM exactly (:mod:`vprscale.baselines.openseqslam`: uint8 patch-normalised
images,
its difference matrix, contrast enhancement and search); ``seqslam_improved`` is vprscale's
variant (:mod:`vprscale.baselines.seqslam`, its departures (a)-(g)), which shares the SAD method's
preprocessing and difference matrix::

    traverse -> OpenSeqSLAM's uint8 images    baselines/{d}/{traverse}/openseqslam_input.npy
    two of them -> its difference matrix      baselines/{d}/{ref}/{query}/openseqslam_difference.npy
    that matrix -> ``seqslam``                matches/{d}/{ref}/{query}/seqslam.npz
    traverse -> 64x32 grey, float z-scores    baselines/{d}/{traverse}/seqslam_input.npy
    two of them -> SAD differences            baselines/{d}/{ref}/{query}/sad_difference.npy
    that matrix -> ``sad`` (similarity -D)    matches/{d}/{ref}/{query}/sad.npz
    that matrix -> ``seqslam_improved``       matches/{d}/{ref}/{query}/seqslam_improved.npz

In ``topk`` matching mode the ``sad`` method is computed by faiss top-K L1 retrieval straight from
the preprocessed images (no full matrix); SeqSLAM always needs the full matrix.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vprscale.baselines import seqslam as sq
from vprscale.datasets.index import load_index
from vprscale.io import save_npy
from vprscale.log import logger
from vprscale.match.matchfile import Matches, match_descriptors, save_matches


def seqslam_conf(config: dict) -> dict:
    """SeqSLAM parameters of a validated config, with the matching chunk size."""
    return sq.merge_conf({**config["seqslam"], "chunk_size": config["matching"]["chunk_size"]})


def preprocess_stage(
    config: dict, index_file: str | Path, output: str | Path, threads: int = 1
) -> np.ndarray:
    """Downsample and patch-normalise every frame of one traverse; write ``(N, h, w)`` float32.

    The frames are those of the traverse's index (``results/index/...json``), checked unchanged
    since it was written. ``threads`` image decoders run in parallel (the rule's ``threads:``).
    """
    index = load_index(index_file)
    paths = index.verify()
    conf = seqslam_conf(config)
    logger.info(
        "preprocessing %d frames of %s/%s with %s", len(paths), index.dataset, index.traverse, conf
    )
    images = sq.preprocess_traverse(paths, conf, num_workers=threads)
    save_npy(output, images)
    return images


def difference_stage(
    config: dict, query_input: str | Path, reference_input: str | Path, output: str | Path
) -> np.ndarray:
    """SAD difference matrix ``(Q, R)`` (mean absolute difference per pixel, lower = better)."""
    query, reference = np.load(query_input), np.load(reference_input)
    t0 = time.perf_counter()
    D = sq.difference_matrix(query, reference, chunk_size=config["matching"]["chunk_size"])
    logger.info("difference matrix %s in %.2f s", D.shape, time.perf_counter() - t0)
    save_npy(output, D)
    return D


def sad_stage(config: dict, inputs: dict, output: str | Path) -> Matches:
    """``sad`` matches: from the difference matrix, or by top-K L1 retrieval in topk mode."""
    mconf = config["matching"]
    meta = {"method": "sad", "params": seqslam_conf(config)}
    if mconf["mode"] == "topk":
        query, reference = np.load(inputs["query"]), np.load(inputs["reference"])
        matches = match_descriptors(query, reference, "l1", mconf, meta)
    else:
        D = np.load(inputs["difference"])
        matches = Matches(similarity=sq.sad_similarity(D), meta={**meta, "metric": "l1"})
    save_matches(output, matches)
    return matches


def openseqslam_preprocess_stage(
    config: dict, index_file: str | Path, output: str | Path, threads: int = 1
) -> np.ndarray:
    """OpenSeqSLAM's preprocessing of one traverse: ``(N, h, w)`` uint8 (rgb2gray, patches)."""
    from vprscale.baselines import openseqslam as osq

    index = load_index(index_file)
    paths = index.verify()
    conf = seqslam_conf(config)
    images = osq.preprocess_traverse_exact(paths, conf, num_workers=threads)
    save_npy(output, images)
    return images


def openseqslam_difference_stage(
    config: dict, query_input: str | Path, reference_input: str | Path, output: str | Path
) -> np.ndarray:
    """OpenSeqSLAM's difference matrix ``(Q, R)``: integer SAD / number of references."""
    from vprscale.baselines import openseqslam as osq

    query, reference = np.load(query_input), np.load(reference_input)
    t0 = time.perf_counter()
    D = osq.difference_matrix_exact(query, reference, chunk_size=config["matching"]["chunk_size"])
    logger.info("OpenSeqSLAM difference matrix %s in %.2f s", D.shape, time.perf_counter() - t0)
    save_npy(output, D)
    return D


def seqslam_stage(
    config: dict, difference: str | Path, output: str | Path, threads: int = 1
) -> Matches:
    """``seqslam`` matches: OpenSeqSLAM's contrast enhancement and search, exactly.

    The first and last ``ds/2`` queries get no match, as in OpenSeqSLAM: their similarity rows are
    ``-inf`` (no candidate: never accepted, not recalled at any K). Confidence = ``1 - min/min2``.
    """
    from vprscale.baselines import openseqslam as osq

    conf = seqslam_conf(config)
    D = np.load(difference)
    t0 = time.perf_counter()
    result = osq.openseqslam(D, conf, num_threads=threads)
    logger.info("OpenSeqSLAM on %s in %.2f s with %s", D.shape, time.perf_counter() - t0, conf)
    similarity = result["similarity"]
    similarity[~result["matched"]] = -np.inf
    matches = Matches(
        similarity=similarity,
        confidence=result["confidence"],
        meta={"method": "seqslam", "variant": "openseqslam-exact", "params": conf},
    )
    save_matches(output, matches)
    return matches


def seqslam_improved_stage(
    config: dict, difference: str | Path, output: str | Path, threads: int = 1
) -> Matches:
    """``seqslam_improved`` matches: vprscale's SeqSLAM (:mod:`vprscale.baselines.seqslam`) over
    the SAD
    difference matrix of float z-scores.

    The sequence search runs in ``threads`` threads (the rule's ``threads:``).
    """
    conf = seqslam_conf(config)
    D = np.load(difference)
    t0 = time.perf_counter()
    result = sq.seqslam(D, conf, num_threads=threads)
    logger.info("SeqSLAM on %s in %.2f s with %s", D.shape, time.perf_counter() - t0, conf)
    matches = Matches(
        similarity=result["similarity"],
        confidence=result["confidence"],
        meta={"method": "seqslam_improved", "params": conf},
    )
    save_matches(output, matches)
    return matches
