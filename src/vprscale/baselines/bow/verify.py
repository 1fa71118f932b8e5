"""Step 5 of the bag-of-words: geometric verification of the bow candidates (method
``bow_verified``).

Rule ``verify_bow`` (:func:`verify_bow`): each query's first ``verify_top_k`` bow candidates are
re-scored by the RANSAC inlier count of their ratio-test SIFT matches (:func:`verify_pair`);
the scores are in the package docstring (:mod:`vprscale.baselines.bow`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from vprscale.baselines.bow.sift import SiftFeatures, load_sift, open_sift
from vprscale.log import job_threads, logger
from vprscale.match.matchfile import Matches, load_matches, save_matches
from vprscale.match.similarity import TopK, topk_from_similarity

# the merged bow conf's keys that verification reads
CONF_KEYS = (
    "verify_top_k",
    "ratio",
    "geometry",
    "ransac_threshold",
    "ransac_confidence",
    "ransac_max_iters",
)
_VERIFIED_BASE = 2.0  # verified score = base + inliers + tie-break (see the package docstring)
_TIE_WEIGHT = 0.25


class Geometry(NamedTuple):
    """A two-view model that RANSAC fits: OpenCV's estimator (the name of a ``cv2`` function
    taking ``(points1, points2, method, threshold, confidence=, maxIters=)`` and returning
    ``(model, inlier mask)``), its robust method flag (a ``cv2`` constant) and the minimal
    number of matches."""

    finder: str
    method: str
    minimum: int


GEOMETRIES: dict[str, Geometry] = {
    "fundamental": Geometry("findFundamentalMat", "USAC_MAGSAC", 8),
    "homography": Geometry("findHomography", "USAC_MAGSAC", 4),
}


# --------------------------------------------------------------------------- one pair


def ratio_matches(query: np.ndarray, reference: np.ndarray, ratio: float) -> np.ndarray:
    """Lowe's ratio test: ``(M, 2)`` int64 pairs ``(i, j)`` where reference descriptor ``j`` is
    query descriptor ``i``'s nearest neighbour (L2) and ``d1 < ratio * d2``.

    Fewer than two reference descriptors (no second neighbour) -> no matches.
    """
    q = np.asarray(query, np.float32)
    r = np.asarray(reference, np.float32)
    if len(q) == 0 or len(r) < 2:
        return np.zeros((0, 2), np.int64)
    # squared distances up to the per-row constant |q|^2, added back for the two best only
    d2 = np.einsum("ij,ij->i", r, r)[None, :] - 2.0 * (q @ r.T)
    rows = np.arange(len(q))
    best = np.argmin(d2, axis=1)
    first = d2[rows, best].copy()
    d2[rows, best] = np.inf
    second = d2.min(axis=1)
    qn = np.einsum("ij,ij->i", q, q)
    first = np.maximum(first + qn, 0.0)
    second = np.maximum(second + qn, 0.0)
    keep = first < (ratio * ratio) * second
    return np.stack([rows[keep], best[keep]], axis=1).astype(np.int64)


def count_inliers(
    query_keypoints: np.ndarray,
    reference_keypoints: np.ndarray,
    matches: np.ndarray,
    conf: Mapping[str, Any],
) -> int:
    """RANSAC (OpenCV USAC MAGSAC++) inliers of the putative ``matches`` under ``geometry``
    (:data:`GEOMETRIES`), with ``ransac_threshold``, ``ransac_confidence`` and
    ``ransac_max_iters``.

    Fewer matches than the model's minimum (8 for a fundamental matrix, 4 for a homography), a
    degenerate configuration, or no model found -> 0, never an exception.
    """
    import cv2

    geometry = GEOMETRIES[conf["geometry"]]
    if len(matches) < geometry.minimum:
        return 0
    p1 = np.ascontiguousarray(query_keypoints[matches[:, 0]], np.float32)
    p2 = np.ascontiguousarray(reference_keypoints[matches[:, 1]], np.float32)
    try:
        model, mask = getattr(cv2, geometry.finder)(
            p1,
            p2,
            getattr(cv2, geometry.method),
            conf["ransac_threshold"],
            confidence=conf["ransac_confidence"],
            maxIters=conf["ransac_max_iters"],
        )
    except cv2.error as err:  # degenerate input (e.g. all points identical)
        logger.debug("RANSAC failed on %d matches: %s", len(matches), err)
        return 0
    if model is None or mask is None or model.size == 0:
        return 0
    return int(np.count_nonzero(mask))


def verify_pair(
    query_keypoints: np.ndarray,
    query_descriptors: np.ndarray,
    reference_keypoints: np.ndarray,
    reference_descriptors: np.ndarray,
    conf: Mapping[str, Any],
) -> int:
    """Inlier count of one (query, reference) pair: ratio test, then RANSAC."""
    m = ratio_matches(query_descriptors, reference_descriptors, conf["ratio"])
    return count_inliers(query_keypoints, reference_keypoints, m, conf)


def verified_score(inliers: np.ndarray, similarity: np.ndarray) -> np.ndarray:
    """``2 + inliers + 0.25 * clip(cosine, -1, 1)``: above every unverified cosine (<= 1),
    ordered by inlier count, ties broken by the bow cosine."""
    s = np.clip(np.asarray(similarity, np.float64), -1.0, 1.0)
    return (_VERIFIED_BASE + np.asarray(inliers, np.float64) + _TIE_WEIGHT * s).astype(np.float32)


# --------------------------------------------------------------------------- all candidates


def candidates(bow: Matches, top_k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(indices, cosines)`` ``(Q, <= top_k)`` of each query's first bow candidates: the top
    ``top_k`` of a full matrix, the first ``top_k`` columns of a top-K file (``-1``: none)."""
    if bow.similarity is not None:
        cand = topk_from_similarity(bow.similarity, top_k)
        return cand.indices, cand.scores
    return bow.topk.indices[:, :top_k], bow.topk.scores[:, :top_k]


def _check_frames(
    bow: Matches, cand_idx: np.ndarray, matches_file: str, query_h5: str, reference_h5: str
) -> None:
    """Raise ``ValueError`` unless the match file's shape fits the descriptor files' frames."""
    n_q = cand_idx.shape[0]
    n_r = bow.similarity.shape[1] if bow.similarity is not None else None
    with open_sift(query_h5) as h5:
        nq_file = int(h5.attrs["n_images"])
    with open_sift(reference_h5) as h5:
        nr_file = int(h5.attrs["n_images"])
    if nq_file != n_q or (n_r is not None and nr_file != n_r):
        raise ValueError(
            f"{matches_file} has {n_q} queries x {n_r if n_r is not None else '?'} references "
            f"but {query_h5} has {nq_file} frames and {reference_h5} {nr_file}"
        )
    if cand_idx.size and cand_idx.max() >= nr_file:
        raise ValueError(
            f"{matches_file} names reference {cand_idx.max()} but {reference_h5} has "
            f"{nr_file} frames"
        )


def verify_candidates(
    query: SiftFeatures,
    reference: SiftFeatures,
    cand_idx: np.ndarray,
    conf: Mapping[str, Any],
    threads: int = 1,
) -> np.ndarray:
    """``(Q, C)`` int64 inlier counts (:func:`verify_pair`) of every query's candidates
    ``cand_idx`` (``-1``: none, 0 inliers), ``threads`` queries at a time (numpy and OpenCV
    release the GIL)."""
    from threadpoolctl import threadpool_limits

    def verify_query(qi: int) -> np.ndarray:
        out = np.zeros(cand_idx.shape[1], np.int64)
        for j, ri in enumerate(cand_idx[qi]):
            if ri >= 0:
                out[j] = verify_pair(
                    query.keypoints[qi],
                    query.descriptors[qi],
                    reference.keypoints[ri],
                    reference.descriptors[ri],
                    conf,
                )
        return out

    n_q = cand_idx.shape[0]
    # one BLAS thread per worker: the (N_q, N_r) products are small, and OpenBLAS threads
    # spinning beside the pool's threads made the ratio test about twice as slow
    with threadpool_limits(1, user_api="blas"), job_threads(threads) as pool:
        return (
            np.stack(list(pool.map(verify_query, range(n_q))))
            if n_q
            else np.zeros(cand_idx.shape, np.int64)
        )


def verified_matches(
    bow: Matches, cand_idx: np.ndarray, cand_sim: np.ndarray, inliers: np.ndarray, meta: dict
) -> Matches:
    """The ``bow`` match file with its candidates re-scored by :func:`verified_score`, in its
    mode: a full matrix with the candidates' cells replaced, or the top-K columns re-sorted
    (by score, ties by index, empty slots last)."""
    scores = verified_score(inliers, cand_sim)
    n_c = cand_idx.shape[1]
    if bow.similarity is not None:
        sim = np.array(bow.similarity, dtype=np.float32, copy=True)
        rows = np.repeat(np.arange(cand_idx.shape[0]), n_c)
        sim[rows, cand_idx.reshape(-1)] = scores.reshape(-1)
        return Matches(similarity=sim, meta=meta)
    idx = bow.topk.indices.copy()
    sc = bow.topk.scores.astype(np.float32, copy=True)
    valid = idx[:, :n_c] >= 0
    sc[:, :n_c] = np.where(valid, scores, sc[:, :n_c])
    order = np.lexsort((idx, -sc, idx < 0), axis=1)
    return Matches(
        topk=TopK(
            indices=np.take_along_axis(idx, order, axis=1),
            scores=np.take_along_axis(sc, order, axis=1),
        ),
        meta=meta,
    )


def _load_pair(
    query_h5: str | Path, reference_h5: str | Path, cand_idx: np.ndarray
) -> tuple[SiftFeatures, SiftFeatures]:
    """All query frames and the candidate reference frames (:func:`load_sift`), checked to hold
    the same descriptor kind."""
    query = load_sift(query_h5)
    reference = load_sift(reference_h5, frames=np.unique(cand_idx[cand_idx >= 0]))
    if query.descriptor != reference.descriptor:
        raise ValueError(
            f"{query_h5} holds {query.descriptor} but {reference_h5} {reference.descriptor}"
        )
    return query, reference


# --------------------------------------------------------------------------- the stage


def verify_bow(
    conf: Mapping[str, Any],
    inputs: Mapping[str, str],
    output: str,
    threads: int = 1,
) -> Matches:
    """Rule ``verify_bow``: geometric verification of the bow candidates -> a match file.

    ``conf``: :data:`CONF_KEYS` of the merged bow conf (``verify_top_k``, ``ratio``,
    ``geometry``, ``ransac_threshold``, ``ransac_confidence``, ``ransac_max_iters``).
    ``inputs``: ``matches``, the pair's ``bow`` match file; ``query`` and ``reference``, the two
    traverses' descriptor files. ``output``: the ``bow_verified`` match file, in the input's mode
    (full matrix or top-K; see the package docstring). ``threads``: queries verified at a time.

    Each query's first ``verify_top_k`` bow candidates (:func:`candidates`) are re-scored with
    :func:`verified_score` of their inlier count (:func:`verify_candidates`); everything else
    keeps its bow cosine (:func:`verified_matches`). Memory: the descriptors of all queries and
    of the candidate references, as float32.

    Raises:
        ValueError: when the match file is not a cosine (bow) match file, or its shape does not
            match the descriptor files' numbers of frames.
    """
    matches_file, query_h5, reference_h5 = inputs["matches"], inputs["query"], inputs["reference"]
    bow = load_matches(matches_file)
    if bow.meta.get("metric") != "cosine":
        raise ValueError(
            f"{matches_file}: verification needs cosine (bow) matches, got metric "
            f"{bow.meta.get('metric')!r}"
        )
    cand_idx, cand_sim = candidates(bow, conf["verify_top_k"])
    _check_frames(bow, cand_idx, matches_file, query_h5, reference_h5)
    n_q, n_c = cand_idx.shape
    logger.info(
        "verifying the top %d bow candidates of %d queries (%s, ratio %.2f, threshold %.1f px, "
        "%d threads)",
        n_c,
        n_q,
        conf["geometry"],
        conf["ratio"],
        conf["ransac_threshold"],
        threads,
    )
    t0 = time.perf_counter()
    query, reference = _load_pair(query_h5, reference_h5, cand_idx)
    t_load = time.perf_counter() - t0
    inliers = verify_candidates(query, reference, cand_idx, conf, threads)
    n_pairs = int(np.count_nonzero(cand_idx >= 0))
    elapsed = time.perf_counter() - t0 - t_load
    meta = {
        **{k: v for k, v in bow.meta.items() if k not in ("method",)},
        "method": "bow_verified",
        "bow_matches": str(matches_file),
        "verify_top_k": int(n_c),
        "ratio": conf["ratio"],
        "geometry": conf["geometry"],
        "ransac_threshold": conf["ransac_threshold"],
        "score": "2 + inliers + 0.25 * cosine for verified candidates, cosine otherwise",
    }
    matches = verified_matches(bow, cand_idx, cand_sim, inliers, meta)
    save_matches(output, matches)
    logger.info(
        "%d pairs verified in %.1f s (%.1f pairs/s; descriptors loaded in %.1f s), median "
        "inliers of the best candidate %.0f -> %s",
        n_pairs,
        elapsed,
        n_pairs / max(elapsed, 1e-9),
        t_load,
        float(np.median(inliers.max(axis=1))) if inliers.size else 0.0,
        output,
    )
    return matches
