"""Descriptor matching: similarity matrices in bounded memory, and top-K retrieval with faiss.

Conventions (used everywhere in vprscale):

- Matrices are shaped ``(n_queries, n_references)``: rows are query frames, columns are
  database (reference) frames.
- Higher score = more similar. Distances are converted at this boundary: the ``l2`` and ``l1``
  metrics return the *negated* distance, so that ``argmax`` over a row is always the best match.
- ``cosine``: dot product of L2-normalised descriptors, in [-1, 1].
- ``l2``: ``-||q - r||_2`` (Euclidean distance, not squared).
- ``l1``: ``-sum |q - r|`` (sum of absolute differences, SAD).

The full matrix is computed in blocks of ``chunk_size`` query rows so that the working memory
beyond the inputs and the output is ``O(chunk_size * n_references)``.

``l1`` is computed by :mod:`vprscale.match.l1kernel`, a compiled kernel that gives faiss's float32
L1 distances (``faiss.pairwise_distances(..., metric=faiss.METRIC_L1)``, what this metric used
before) bit for bit, as faiss computes them on an AVX2 machine, several times faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METRICS = ("cosine", "l2", "l1")


def _as_2d_float32(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim < 2:
        raise ValueError(f"{name} descriptors must have shape (n, ...) with n >= 1; got {x.shape}")
    x = x.reshape(x.shape[0], -1)
    return np.ascontiguousarray(x, dtype=np.float32)


def _check_pair(query: np.ndarray, reference: np.ndarray, metric: str):
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; expected one of {', '.join(METRICS)}")
    q = _as_2d_float32(query, "query")
    r = _as_2d_float32(reference, "reference")
    if q.shape[1] != r.shape[1]:
        raise ValueError(
            f"query and reference descriptors differ in dimension: {q.shape[1]} vs {r.shape[1]}"
        )
    return q, r


def _row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row, floored at 1e-12, computed a few rows at a time.

    ``np.linalg.norm(x, axis=1)`` would allocate a temporary as large as ``x`` (``x * x``); in
    blocks of ``block`` rows the temporary stays under 16 MiB.
    """
    block = max(1, (1 << 22) // max(x.shape[1], 1))
    norms = np.empty(x.shape[0], dtype=np.float32)
    for start in range(0, x.shape[0], block):
        norms[start : start + block] = np.linalg.norm(x[start : start + block], axis=1)
    return np.maximum(norms, 1e-12)


def _l2_normalise(x: np.ndarray) -> np.ndarray:
    return x / _row_norms(x)[:, None]


def similarity_matrix(
    query: np.ndarray,
    reference: np.ndarray,
    metric: str = "cosine",
    chunk_size: int = 1024,
    threads: int | None = None,
) -> np.ndarray:
    """Full similarity matrix between query and reference descriptors.

    Args:
        query: ``(Q, ...)`` descriptors, flattened to ``(Q, D)``.
        reference: ``(R, ...)`` descriptors, flattened to ``(R, D)``.
        metric: ``cosine``, ``l2`` or ``l1`` (see the module docstring for the sign convention).
        chunk_size: query rows per block; bounds the temporary memory.
        threads: threads of the ``l1`` kernel; by default faiss's OpenMP thread count
            (``faiss.omp_get_max_threads()``, which a job's thread limit sets), the threads the
            former faiss path used. The results do not depend on it. ``cosine`` and ``l2`` use
            numpy's BLAS with its own thread setting.

    Returns:
        ``(Q, R)`` float32, higher = more similar.
    """
    q, r = _check_pair(query, reference, metric)
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    out = np.empty((q.shape[0], r.shape[0]), dtype=np.float32)
    if metric == "cosine":
        # (q . r) / (|q| |r|): scaling the dot products instead of normalising copies of the
        # descriptors keeps the extra memory at O(Q + R) (a normalised copy of the reference
        # would be as large as the reference itself).
        r_inv_norm = 1.0 / _row_norms(r)
        for start in range(0, q.shape[0], chunk_size):
            block = q[start : start + chunk_size]
            view = out[start : start + chunk_size]
            np.matmul(block, r.T, out=view)
            view *= (1.0 / _row_norms(block))[:, None]
            view *= r_inv_norm[None, :]
    elif metric == "l2":
        r_sq = np.einsum("ij,ij->i", r, r)
        for start in range(0, q.shape[0], chunk_size):
            block = q[start : start + chunk_size]
            view = out[start : start + chunk_size]
            np.matmul(block, r.T, out=view)
            view *= -2.0
            view += np.einsum("ij,ij->i", block, block)[:, None]
            view += r_sq[None, :]
            np.maximum(view, 0.0, out=view)
            np.sqrt(view, out=view)
            np.negative(view, out=view)
    else:  # l1: numpy broadcasting would need Q*R*D memory; the kernel needs none of it
        from vprscale.match.l1kernel import l1_distances

        threads = _l1_threads(threads)
        for start in range(0, q.shape[0], chunk_size):
            view = out[start : start + chunk_size]
            l1_distances(q[start : start + chunk_size], r, threads=threads, out=view, negate=True)
    return out


def _l1_threads(threads: int | None) -> int:
    """``threads`` (an integer >= 1), or faiss's OpenMP thread count for None."""
    if threads is None:
        import faiss

        return max(1, int(faiss.omp_get_max_threads()))
    from vprscale.baselines.sadkernel import check_threads

    return check_threads(threads)


def _l1_similarity_faiss(
    query: np.ndarray, reference: np.ndarray, chunk_size: int = 1024
) -> np.ndarray:
    """The ``l1`` similarity as :func:`similarity_matrix` computed it before
    :mod:`vprscale.match.l1kernel`: ``-faiss.pairwise_distances(..., METRIC_L1)`` in blocks of
    ``chunk_size`` query rows, in faiss's OpenMP threads. For the bench and the tests that
    compare the two (bit for bit on AVX2 machines)."""
    import faiss

    q, r = _check_pair(query, reference, "l1")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    out = np.empty((q.shape[0], r.shape[0]), dtype=np.float32)
    for start in range(0, q.shape[0], chunk_size):
        block = q[start : start + chunk_size]
        out[start : start + chunk_size] = -faiss.pairwise_distances(
            block, r, metric=faiss.METRIC_L1
        )
    return out


@dataclass(frozen=True)
class TopK:
    """Ranked retrieval result: ``indices[q, j]`` is query q's j-th best reference.

    ``scores`` follow the similarity convention of :func:`similarity_matrix` (higher = better),
    sorted in descending order along each row.
    """

    indices: np.ndarray  # (Q, K) int64
    scores: np.ndarray  # (Q, K) float32


def _topk_rows(sim: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` of each row of a 2-D block, ties to the lowest index; see topk_from_similarity."""
    if k < sim.shape[1]:
        part = np.argpartition(-sim, k - 1, axis=1)[:, :k]
        part_scores = np.take_along_axis(sim, part, axis=1)
        # argpartition keeps an arbitrary subset of the references tied with the k-th best score;
        # rows where such a tie straddles the cut are redone with a stable sort, so that ties
        # always go to the lowest reference indices (consistent with argmax).
        kth = part_scores[:, k - 1 : k]  # position k-1 holds exactly the k-th best score
        tied_total = np.count_nonzero(sim == kth, axis=1)
        tied_kept = np.count_nonzero(part_scores == kth, axis=1)
        redo = np.flatnonzero(tied_total > tied_kept)
        if redo.size:
            part[redo] = np.argsort(-sim[redo], axis=1, kind="stable")[:, :k]
            part_scores[redo] = np.take_along_axis(sim[redo], part[redo], axis=1)
    else:
        part = np.broadcast_to(np.arange(sim.shape[1]), sim.shape)
        part_scores = sim
    # sort by score descending, then by index ascending (lexsort uses the last key first)
    order = np.lexsort((part, -part_scores), axis=1)
    return np.take_along_axis(part, order, axis=1), np.take_along_axis(part_scores, order, axis=1)


_FLOAT32 = np.finfo(np.float32)


def to_float32(scores: np.ndarray) -> np.ndarray:
    """``scores`` as float32, finite values clipped to float32's finite range.

    A finite float64 beyond +-3.4e38 would otherwise become +-inf, and ``-inf`` means "not a
    candidate" to the evaluation; ``+-inf`` and NaN stay as they are.
    """
    scores = np.asarray(scores)
    if scores.dtype == np.float32 or not np.issubdtype(scores.dtype, np.floating):
        return scores.astype(np.float32)
    clipped = np.clip(scores, _FLOAT32.min, _FLOAT32.max)
    return np.where(np.isinf(scores), scores, clipped).astype(np.float32)


def topk_from_similarity(similarity: np.ndarray, k: int, block_rows: int = 1024) -> TopK:
    """The ``k`` best references of each query from a full ``(Q, R)`` similarity matrix.

    Ties are broken by the lower reference index (stable), as ``argmax`` does, so
    ``indices[:, 0] == similarity.argmax(axis=1)``. ``k`` is clamped to ``R``. Rows are processed
    ``block_rows`` at a time, so the temporaries are ``O(block_rows * R)``.
    """
    sim = np.asarray(similarity)
    if sim.ndim != 2:
        raise ValueError(
            f"similarity must be a 2-D (n_queries, n_references) matrix; got shape {sim.shape}"
        )
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if sim.shape[1] < 1:
        raise ValueError(f"similarity has no reference columns: shape {sim.shape}")
    k = min(k, sim.shape[1])
    indices = np.empty((sim.shape[0], k), dtype=np.int64)
    scores = np.empty((sim.shape[0], k), dtype=np.float32)
    for start in range(0, sim.shape[0], block_rows):
        rows = slice(start, start + block_rows)
        indices[rows], block_scores = _topk_rows(sim[rows], k)
        scores[rows] = to_float32(block_scores)
    return TopK(indices=indices, scores=scores)


def topk_faiss(
    query: np.ndarray,
    reference: np.ndarray,
    metric: str = "cosine",
    k: int = 100,
    chunk_size: int = 1024,
) -> TopK:
    """Exact top-``k`` retrieval with faiss's brute-force search, without forming the full matrix.

    Returns the same best matches as ``topk_from_similarity(similarity_matrix(...), k)`` up to
    floating-point ties; scores use the same sign convention (negated distances for l2 / l1).
    Queries are searched in blocks of ``chunk_size`` rows with ``faiss.knn``, which reads the
    reference array in place (no index copy): the memory beyond the inputs is one query block,
    plus one L2-normalised copy of the references for ``cosine``.
    """
    import faiss

    q, r = _check_pair(query, reference, metric)
    k = min(k, r.shape[0])
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    faiss_metric = {"cosine": faiss.METRIC_INNER_PRODUCT, "l2": faiss.METRIC_L2}
    database = _l2_normalise(r) if metric == "cosine" else r
    indices = np.empty((q.shape[0], k), dtype=np.int64)
    scores = np.empty((q.shape[0], k), dtype=np.float32)
    for start in range(0, q.shape[0], chunk_size):
        block = q[start : start + chunk_size]
        if metric == "cosine":
            block = _l2_normalise(block)
        found, idx = faiss.knn(block, database, k, metric=faiss_metric.get(metric, faiss.METRIC_L1))
        if metric == "l2":  # faiss returns squared distances
            found = -np.sqrt(np.maximum(found, 0.0))
        elif metric == "l1":
            found = -found
        indices[start : start + chunk_size] = idx
        scores[start : start + chunk_size] = found
    return TopK(indices=indices, scores=scores)
