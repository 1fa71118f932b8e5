"""Metrics of single-best-match visual place recognition: PR curves, two AUCs and Recall@K.

Their bootstrap confidence intervals are in :mod:`vprscale.eval.bootstrap`, and
:func:`vprscale.eval.evaluate.evaluate_matches` computes all of them for one run.

Axes
    Similarity matrices and ground truth are shaped ``(n_queries, n_references)``: row ``q`` is a
    query frame, column ``r`` a database (reference) frame; higher similarity = better match.
    (VPR_Tutorial stores ``S`` as ``(n_db, n_queries)``: transpose it before comparing.)

Ground truth
    ``gt[q, r]`` (a boolean ndarray or any scipy.sparse matrix, same shape as the similarity) is
    True when reference ``r`` shows the place of query ``q`` within the *hard* tolerance.
    The optional *soft* ground truth is a wider tolerance (a superset of hard). References that
    are soft-but-not-hard matches are **ignored**: they are removed from the ranking (their
    similarity is set to ``-inf``) before the best match is chosen, so the query is scored
    through its best non-ignored reference instead. Picking a nearby-but-not-quite frame
    therefore neither helps (it is not a true positive) nor hurts (it is not a false positive,
    and it does not hide the query's next-best reference): soft matches are simply not judged.
    A query with no hard match still takes part in precision (its accepted best match is a false
    positive) but not in the recall denominator.

    VPR_Tutorial used to do the same in single-match mode (it set those similarities to the
    matrix minimum, which can tie with real minima; ``-inf`` cannot) but in 2025 stopped
    accepting a soft ground truth there and recommends a *dilated hard* ground truth instead,
    i.e. counting every reference within the wider tolerance as a true match. Both are available
    here: a ground truth with a tolerance but no soft band is the dilated-hard convention (set the
    tolerance to the wide value), one with a soft band is the ignore-the-band convention above.
    They give different numbers: with a dilated hard ground truth a best match within the wide
    band is a true positive, where the soft band skips it and judges the next-best reference.

Best matches and scores
    Each query's best match is the argmax of its (soft-filtered) row, ties going to the lowest
    reference index. Its score is the maximum similarity, or ``confidence[q]`` when the matcher
    supplies a per-query confidence (SeqSLAM). In a full similarity matrix ``-inf`` means "not a
    candidate": such a reference is never ranked, and a query whose every reference is ``-inf``
    (or ignored) has no candidate: index ``-1``, score ``-inf``, never accepted at any threshold
    (a false negative when it has a true match). Every finite similarity, however large in
    magnitude, is a candidate: the ranking and the best score are taken in the matrix's own
    precision (a float64 ``-1e300`` is not rounded to a float32 ``-inf``).

The two AUC definitions
    Both integrate precision over recall along the curve obtained by thresholding the best-match
    scores (a query is accepted when ``score >= threshold``; TP = accepted and correct, FP =
    accepted and wrong; queries tied on a score are accepted together), but they normalise
    recall differently:

    * :func:`auc` (SeqSLAM / VPR_Tutorial): ``recall = TP / (number of queries that have a true
      match)``. This is VPR_Tutorial's ``createPR(S, GThard, GTsoft, matching='single')``
      integrated with ``np.trapz(P, R)``, except that we evaluate every distinct score as a
      threshold (exact) where ``createPR`` samples ``n_thresh=100`` evenly spaced ones; both
      start at (recall 0, precision 1). VPR_Tutorial's demo calls ``createPR`` with its default
      ``matching='multi'``, which thresholds every query-reference pair (recall over all true
      pairs, not over queries) and gives a different number: compare ours with
      ``matching='single'`` only. A query whose best match is wrong can never be recovered, so the
      curve ends at ``recall = Recall@1`` and the area is at most Recall@1.
    * :func:`auc_vprbench` (VPR-Bench): ``sklearn.metrics.auc`` of
      ``sklearn.metrics.precision_recall_curve(correct, scores)``. Here the positives are the
      *correct best matches*, so ``recall = TP / (number of correct best matches)`` always
      reaches 1 and wrong matches only cost precision where they outscore correct ones.

    They give very different numbers from the same matches: with 4 queries scored
    [0.9, 0.8, 0.7, 0.6] and correct [T, F, T, T], ``auc = 55/96 = 0.573`` but ``auc_vprbench =
    55/72 = 0.764`` (the same curve with recall stretched by 4/3). A matcher that is right on 10%
    of the queries, with those 10% scored highest, has ``auc = 0.1`` and ``auc_vprbench = 1``.
    Report which one a number is.

Recall@K
    Fraction of the queries **with a true match** that have one among their K best-ranked
    (non-ignored) references; Recall@1 equals the fraction of those queries whose best match is
    correct. The denominator leaves out the queries without a true match (VPR-Bench divides by
    all queries; the two agree where every query has a true match). Equal
    similarities are ranked lowest reference index first (stable, as ``argmax``), for a full
    matrix and for a top-K input alike; VPR_Tutorial's ``recallAtK`` takes the last K of an
    unstable ``argsort``, which orders ties arbitrarily.

Inputs may be a full similarity matrix or a precomputed top-K retrieval (``TopK`` from
:mod:`vprscale.match.similarity` or an ``(indices, scores)`` pair, e.g. from faiss); in the latter
case
soft-not-hard references (and faiss' ``-1`` padding) are filtered out of each ranked list, and a
query whose K candidates are all ignored has no candidate. A top-K list is only as good as its
length: a soft-not-hard reference takes a place in it, so Recall@K needs ``K`` comfortably above
``max(ks)`` when there is a soft ground truth (:func:`recall_at_k` raises where the list is too
short to decide). Match files store float32 similarities and top-K scores
(:mod:`vprscale.match.matchfile`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from vprscale.match.similarity import topk_from_similarity

__all__ = [
    "BestMatches",
    "auc",
    "auc_vprbench",
    "best_matches",
    "pr_area",
    "pr_curve",
    "recall_at_100_precision",
    "recall_at_k",
]

DEFAULT_KS = (1, 5, 10)


# --------------------------------------------------------------------------- ground truth


class _GroundTruth:
    """A boolean ``(Q, R)`` relation, dense (``ndarray``) or as sorted flat keys ``q * R + r``."""

    def __init__(self, dense: np.ndarray | None, keys: np.ndarray | None, shape: tuple[int, int]):
        self.dense = dense
        self.keys = keys
        self.shape = shape

    @classmethod
    def parse(cls, x: Any, name: str) -> _GroundTruth:
        if sp.issparse(x):
            m = sp.csr_array(x, copy=True)
            if m.ndim != 2:
                raise ValueError(f"{name} must be 2-D (n_queries, n_references); got {m.shape}")
            m.sum_duplicates()
            if m.dtype != bool and not np.isin(m.data, (0, 1)).all():
                raise ValueError(f"{name} must be boolean (or 0/1)")
            m.data = m.data.astype(bool)
            m.eliminate_zeros()
            m.sort_indices()
            shape = (int(m.shape[0]), int(m.shape[1]))
            rows = np.repeat(np.arange(shape[0], dtype=np.int64), np.diff(m.indptr))
            keys = rows * shape[1] + m.indices.astype(np.int64)
            return cls(None, keys, shape)
        a = np.asarray(x)
        if a.ndim != 2:
            raise ValueError(f"{name} must be 2-D (n_queries, n_references); got shape {a.shape}")
        if a.dtype != bool:
            if not np.isin(a, (0, 1)).all():
                raise ValueError(f"{name} must be boolean (or 0/1)")
            a = a.astype(bool)
        return cls(a, None, (int(a.shape[0]), int(a.shape[1])))

    def flat_keys(self) -> np.ndarray:
        if self.keys is not None:
            return self.keys
        return np.flatnonzero(self.dense).astype(np.int64)

    def row_any(self) -> np.ndarray:
        if self.dense is not None:
            return self.dense.any(axis=1)
        out = np.zeros(self.shape[0], dtype=bool)
        out[self.keys // max(self.shape[1], 1)] = True
        return out

    def lookup(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``gt[rows, cols]`` elementwise (broadcast); a negative column gives False."""
        rows, cols = np.broadcast_arrays(np.asarray(rows, np.int64), np.asarray(cols, np.int64))
        valid = cols >= 0
        safe = np.where(valid, cols, 0)
        if self.dense is not None:
            return self.dense[rows, safe] & valid
        if self.keys.size == 0:
            return np.zeros(rows.shape, dtype=bool)
        q = rows * self.shape[1] + safe
        pos = np.minimum(np.searchsorted(self.keys, q), self.keys.size - 1)
        return (self.keys[pos] == q) & valid

    def ignored(self, soft: _GroundTruth) -> _GroundTruth | None:
        """The soft-but-not-hard relation ``soft & ~self`` (None when empty)."""
        if self.dense is not None and soft.dense is not None:
            mask = soft.dense & ~self.dense
            return _GroundTruth(mask, None, self.shape) if mask.any() else None
        keys = np.setdiff1d(soft.flat_keys(), self.flat_keys(), assume_unique=True)
        return _GroundTruth(None, keys, self.shape) if keys.size else None


def _parse_gt(gt: Any, soft: Any) -> tuple[_GroundTruth, _GroundTruth | None]:
    hard = _GroundTruth.parse(gt, "gt")
    if soft is None:
        return hard, None
    soft_gt = _GroundTruth.parse(soft, "soft")
    if soft_gt.shape != hard.shape:
        raise ValueError(
            f"soft ground truth shape {soft_gt.shape} does not match gt shape {hard.shape}"
        )
    return hard, hard.ignored(soft_gt)


def _compact(indices: np.ndarray, scores: np.ndarray, invalid: np.ndarray, k: int):
    """Rank each row (valid first, score descending, index ascending), keep ``k`` columns and
    set the invalid entries to index -1 / score -inf."""
    order = np.lexsort((indices, -scores, invalid), axis=1)[:, :k]
    idx = np.take_along_axis(indices, order, axis=1)
    sc = np.take_along_axis(scores, order, axis=1)
    bad = np.take_along_axis(invalid, order, axis=1)
    return np.where(bad, -1, idx), np.where(bad, -np.inf, sc)


# --------------------------------------------------------------------------- best matches


@dataclass(frozen=True)
class BestMatches:
    """Per-query best-match summary (all arrays have ``n_queries`` rows).

    Attributes:
        index: ``(Q,)`` int64, best reference of each query; ``-1`` when it has no candidate.
        score: ``(Q,)`` float64, the score thresholded for the PR curve: the best similarity, or
            the matcher's per-query confidence; ``-inf`` when the query has no candidate.
        correct: ``(Q,)`` bool, the best match is a hard ground-truth match.
        has_match: ``(Q,)`` bool, the query has at least one hard ground-truth match.
        ranked: ``(Q, K)`` int64, references in decreasing similarity (soft-not-hard ones
            removed), ``ranked[:, 0] == index``; padded with ``-1``.
        n_references: number of references ``R`` (columns of the ground truth).
    """

    index: np.ndarray
    score: np.ndarray
    correct: np.ndarray
    has_match: np.ndarray
    ranked: np.ndarray
    n_references: int

    @property
    def n_queries(self) -> int:
        return int(self.index.shape[0])


def _split_retrieval(similarity: Any) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
    """(indices, scores, None) for a top-K input, (None, None, matrix) for a full matrix."""
    if hasattr(similarity, "indices") and hasattr(similarity, "scores"):
        return np.asarray(similarity.indices), np.asarray(similarity.scores), None
    if isinstance(similarity, tuple) and len(similarity) == 2:
        return np.asarray(similarity[0]), np.asarray(similarity[1]), None
    return None, None, np.asarray(similarity)


def ranked_retrieval(similarity: Any) -> np.ndarray | None:
    """A top-K input's full ranking (score descending, index ascending, ``-1`` for padding and
    ``-inf`` scores), for :func:`recall_at_k` to drop soft-not-hard references from; None for a
    full matrix or an empty top-K."""
    indices, scores, matrix = _split_retrieval(similarity)
    if matrix is not None or indices.shape[1] == 0:
        return None
    indices = indices.astype(np.int64)
    scores = scores.astype(np.float64)
    invalid = (indices < 0) | np.isneginf(scores)
    return _compact(indices, scores, invalid, indices.shape[1])[0]


def best_matches(
    similarity: Any,
    gt: Any,
    soft: Any = None,
    confidence: Any = None,
    k: int = 10,
) -> BestMatches:
    """Best match of each query, its score and correctness, and its top-``k`` ranking.

    Args:
        similarity: either the full ``(Q, R)`` similarity matrix (higher = more similar; ``-inf``
            = not a candidate), or a precomputed top-K retrieval: a ``TopK`` (``.indices``,
            ``.scores``) or a pair ``(indices, scores)`` of ``(Q, K)`` arrays (indices into the
            references, ``-1`` for padding; rows need not be sorted).
        gt: ``(Q, R)`` hard ground truth, boolean ndarray or scipy.sparse.
        soft: optional ``(Q, R)`` soft ground truth; soft-but-not-hard references are ignored
            (removed from the ranking before the best match is chosen).
        confidence: optional ``(Q,)`` per-query score replacing the best similarity (SeqSLAM).
            The best *match* is still the argmax of the similarity.
        k: number of ranked references kept (clamped to ``R``, or to ``K`` for a top-K input).

    Ties go to the lowest reference index (as ``argmax``). A reference whose similarity (or top-K
    score) is ``-inf`` is never ranked; a query with no other reference has no candidate (index
    ``-1``, score ``-inf``) and is never accepted by :func:`pr_curve`. Any finite similarity is a
    candidate, in the matrix's own precision (a float64 matrix is not rounded to float32).
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    hard, ignored = _parse_gt(gt, soft)
    n_q, n_r = hard.shape
    indices, scores, matrix = _split_retrieval(similarity)

    if matrix is not None:
        if matrix.ndim != 2:
            raise ValueError(
                f"similarity must be a (n_queries, n_references) matrix; got shape {matrix.shape}"
            )
        if matrix.shape != hard.shape:
            raise ValueError(
                f"similarity shape {matrix.shape} does not match gt shape {hard.shape}"
            )
        if n_r == 0:
            raise ValueError(f"similarity has no reference columns: shape {matrix.shape}")
        if np.isnan(matrix).any():
            raise ValueError("similarity contains NaN")
        if ignored is not None:
            dtype = matrix.dtype if np.issubdtype(matrix.dtype, np.floating) else np.float64
            matrix = np.array(matrix, dtype=dtype, order="C", copy=True)
            if ignored.dense is not None:
                matrix[ignored.dense] = -np.inf
            else:
                matrix.reshape(-1)[ignored.keys] = -np.inf
        top = topk_from_similarity(matrix, k)
        # TopK ranks in the matrix's precision but stores float32 scores, where a finite float64
        # beyond +-3.4e38 becomes +-inf: read the ranked scores back from the matrix, so that only
        # a true -inf marks "not a candidate"
        own = matrix[np.arange(n_q)[:, None], top.indices]
        ranked = np.where(np.isneginf(own), -1, top.indices)
        top_scores = np.where(ranked[:, :1] >= 0, own[:, :1], -np.inf).astype(np.float64)
    else:
        if indices.ndim != 2 or indices.shape != scores.shape:
            raise ValueError(
                f"top-K indices and scores must be (n_queries, K) arrays of the same shape; got "
                f"{indices.shape} and {scores.shape}"
            )
        if indices.shape[0] != n_q:
            raise ValueError(
                f"top-K retrieval has {indices.shape[0]} queries (shape {indices.shape}) but gt "
                f"shape {hard.shape} has {n_q}"
            )
        if not np.issubdtype(indices.dtype, np.integer):
            raise ValueError(f"top-K indices must be integers; got dtype {indices.dtype}")
        if indices.size and (indices.min() < -1 or indices.max() >= n_r):
            raise ValueError(
                f"top-K indices must lie in [-1, {n_r}) for gt shape {hard.shape}; got range "
                f"[{indices.min()}, {indices.max()}]"
            )
        scores = scores.astype(np.float64)
        if np.isnan(scores).any():
            raise ValueError("top-K scores contain NaN")
        indices = indices.astype(np.int64)
        rows = np.arange(n_q)[:, None]
        invalid = (indices < 0) | np.isneginf(scores)
        if ignored is not None:
            invalid |= ignored.lookup(rows, indices)
        ranked, top_scores = _compact(indices, scores, invalid, min(k, max(indices.shape[1], 1)))
        if ranked.shape[1] == 0:
            ranked = np.full((n_q, 1), -1, dtype=np.int64)
            top_scores = np.full((n_q, 1), -np.inf)

    index = ranked[:, 0].astype(np.int64)
    score = top_scores[:, 0].astype(np.float64)
    if confidence is not None:
        conf = np.asarray(confidence, dtype=np.float64)
        if conf.shape != (n_q,):
            raise ValueError(
                f"confidence shape {conf.shape} does not match the number of queries: ({n_q},)"
            )
        if np.isnan(conf).any():
            raise ValueError("confidence contains NaN")
        score = np.where(index >= 0, conf, -np.inf)
    correct = hard.lookup(np.arange(n_q), index)
    return BestMatches(
        index=index,
        score=score,
        correct=correct,
        has_match=hard.row_any(),
        ranked=ranked.astype(np.int64),
        n_references=n_r,
    )


# --------------------------------------------------------------------------- curves and AUCs


def check_1d(arrays: Sequence[tuple[str, Any]], dtypes: Sequence[type]) -> list[np.ndarray]:
    """The named arrays as 1-D arrays of ``dtypes``, all of one shape, the first without NaN."""
    out = [np.asarray(a, dtype=d) for (_, a), d in zip(arrays, dtypes, strict=True)]
    for (name, _), a in zip(arrays, out, strict=True):
        if a.ndim != 1:
            raise ValueError(f"{name} must be a 1-D (n_queries,) array; got shape {a.shape}")
    first_name, first = arrays[0][0], out[0]
    for (name, _), a in zip(arrays[1:], out[1:], strict=True):
        if a.shape != first.shape:
            raise ValueError(
                f"{name} shape {a.shape} does not match {first_name} shape {first.shape}"
            )
    if np.isnan(out[0]).any():
        raise ValueError(f"{first_name} contain NaN")
    return out


def pr_curve(
    scores: Any, correct: Any, has_match: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact precision-recall curve of the best matches thresholded on their scores.

    Args:
        scores: ``(Q,)`` best-match scores (``-inf`` = no candidate, never accepted).
        correct: ``(Q,)`` bool, the best match is a true (hard) match.
        has_match: ``(Q,)`` bool, the query has a true match (``correct`` implies it).

    Returns:
        ``(precision, recall, thresholds)``, float64 arrays of length ``1 + number of distinct
        finite scores``. Point 0 is (recall 0, precision 1, threshold ``+inf``: nothing
        accepted); point ``i >= 1`` accepts the queries with ``score >= thresholds[i]``, the
        thresholds being the distinct scores in descending order (tied queries are accepted
        together). ``precision = TP / (TP + FP)``, ``recall = TP / has_match.sum()``; recall is
        0 everywhere when no query has a match.
    """
    s, c, h = check_1d(
        [("scores", scores), ("correct", correct), ("has_match", has_match)],
        [np.float64, bool, bool],
    )
    if (c & ~h).any():
        raise ValueError("a query marked correct must also be marked has_match")
    n_pos = int(h.sum())
    cand = ~np.isneginf(s)
    s, c = s[cand], c[cand]
    order = np.argsort(-s, kind="stable")
    s, c = s[order], c[order]
    tp = np.cumsum(c)
    fp = np.cumsum(~c)
    # last position of each run of equal scores = one threshold per distinct score
    ends = np.flatnonzero(np.append(s[1:] != s[:-1], True)) if s.size else np.zeros(0, int)
    tp, fp = tp[ends].astype(np.float64), fp[ends].astype(np.float64)
    precision = np.concatenate(([1.0], tp / (tp + fp)))
    recall = np.concatenate(([0.0], tp / n_pos if n_pos else np.zeros_like(tp)))
    thresholds = np.concatenate(([np.inf], s[ends]))
    return precision, recall, thresholds


def pr_area(precision: np.ndarray, recall: np.ndarray) -> float:
    """Area under the points of :func:`pr_curve` by the trapezoid rule over recall."""
    return float(np.trapezoid(precision, recall))


def auc(scores: Any, correct: Any, has_match: Any) -> float:
    """Area under :func:`pr_curve` by the trapezoid rule over recall (``np.trapz(P, R)``).

    The SeqSLAM / VPR_Tutorial AUC: recall is relative to all queries that have a true match,
    so the area is at most Recall@1; 0.0 when no best match is correct (or no query has a
    match), 1.0 for a matcher whose every query has a match and is correctly matched. It is
    VPR_Tutorial's ``createPR(S, GThard, GTsoft, matching='single')`` followed by
    ``np.trapz(P, R)``, with a threshold at every distinct score instead of 100 evenly spaced
    ones (not ``matching='multi'``, the default its demo uses: that thresholds every
    query-reference pair and gives another number).
    """
    precision, recall, _ = pr_curve(scores, correct, has_match)
    return pr_area(precision, recall)


def auc_vprbench(scores: Any, correct: Any) -> float:
    """VPR-Bench's AUC: ``sklearn.metrics.auc(recall, precision)`` of
    ``sklearn.metrics.precision_recall_curve(correct, scores)``.

    Positives are the correct best matches, so recall is relative to their number and always
    reaches 1. Queries with no candidate (score ``-inf``) are left out. Degenerate cases,
    defined here instead of letting sklearn warn: no query, or no correct best match -> 0.0
    (sklearn would warn and return a meaningless area); every best match correct -> sklearn's
    value, 1.0 (precision is 1 at every threshold).
    """
    s, c = check_1d([("scores", scores), ("correct", correct)], [np.float64, bool])
    cand = ~np.isneginf(s)
    s, c = s[cand], c[cand]
    if s.size == 0 or not c.any():
        return 0.0
    precision, recall = _sklearn_precision_recall_curve(c, s)
    # sklearn.metrics.auc: recall decreases along the curve, so the trapezoid area is negated
    return float(-np.trapezoid(precision, recall))


def _sklearn_precision_recall_curve(correct: np.ndarray, scores: np.ndarray):
    """scikit-learn's ``precision_recall_curve(correct, scores)`` (``drop_intermediate=False``),
    computed here so that an evaluation job does not pay scikit-learn's ~2 s import (the tests
    compare the two on random and tied scores).

    The same steps as sklearn's ``_binary_clf_curve``: a stable descending sort, one point per
    distinct score, true/false positives counted up to it; then precision ``tp / (tp + fp)`` and
    recall ``tp / tp[-1]``, reversed, with the final point ``(precision 1, recall 0)``.
    """
    order = np.argsort(scores, kind="mergesort")[::-1]
    s, y = scores[order], correct[order].astype(np.float64)
    distinct = np.where(np.diff(s))[0]
    thresholds = np.r_[distinct, y.size - 1]
    tps = np.cumsum(y)[thresholds]
    fps = 1 + thresholds - tps
    ps = tps + fps
    precision = np.divide(tps, ps, out=np.zeros_like(tps), where=ps != 0)
    recall = np.ones_like(tps) if tps[-1] == 0 else tps / tps[-1]
    return np.hstack((precision[::-1], 1.0)), np.hstack((recall[::-1], 0.0))


def recall_at_100_precision(scores: Any, correct: Any, has_match: Any) -> float:
    """Largest recall of :func:`pr_curve` among its points with precision exactly 1.

    0.0 when the highest-scored query is wrong (only the starting point has precision 1).
    Queries tied on a score are accepted together, so a wrong query tied with a correct one
    ends precision 1 at that threshold.
    """
    precision, recall, _ = pr_curve(scores, correct, has_match)
    return float(recall[precision == 1.0].max())


def recall_at_k(
    ranked_indices: Any, gt: Any, ks: Iterable[int] = DEFAULT_KS, soft: Any = None
) -> dict[int, float]:
    """Recall@K: fraction of the queries with a true match having one among their top ``k``.

    Args:
        ranked_indices: ``(Q, K)`` integer reference indices, best first, ``-1`` for padding
            (e.g. ``BestMatches.ranked`` or ``TopK.indices``). The order is taken as given;
            :func:`best_matches` and :mod:`vprscale.match.similarity` rank equal similarities lowest
            reference index first. Padding marks the end of a query's candidates (no reference
            beyond the list is one), so with ``soft`` pass a top-K list itself, not the
            ``BestMatches.ranked`` made from it, whose padding includes the dropped references.
        gt: ``(Q, R)`` hard ground truth (boolean ndarray or scipy.sparse).
        ks: the cut-offs; each must be ``<= K`` unless the ranking covers all ``R`` references.
        soft: optional soft ground truth; soft-not-hard references are dropped from each
            ranking first (so the top ``k`` are the ``k`` best non-ignored ones).

    Returns:
        ``{k: recall}``; the denominator is the number of queries with at least one hard match
        (queries without one are left out; VPR-Bench divides by all queries). 0.0 for every
        ``k`` when no query has a true match.

    Raises:
        ValueError: when a cut-off exceeds the ranking, or when, with ``soft``, dropping the
            soft-not-hard references leaves some query with fewer than ``k`` ranked references
            and no true match among them while its ranking is truncated (``K < R``, no padding):
            its top ``k`` non-ignored references lie partly beyond the ranking, so recall@k
            cannot be decided from it. Rank more references per query.
    """
    hard, ignored = _parse_gt(gt, soft)
    ranked = np.asarray(ranked_indices)
    if ranked.ndim != 2 or not np.issubdtype(ranked.dtype, np.integer):
        raise ValueError(
            f"ranked_indices must be an integer (n_queries, K) array; got shape {ranked.shape}, "
            f"dtype {ranked.dtype}"
        )
    if ranked.shape[0] != hard.shape[0]:
        raise ValueError(
            f"ranked_indices shape {ranked.shape} does not match gt shape {hard.shape} "
            "(different numbers of queries)"
        )
    if ranked.size and (ranked.min() < -1 or ranked.max() >= hard.shape[1]):
        raise ValueError(f"ranked_indices must lie in [-1, {hard.shape[1]}) for gt {hard.shape}")
    ranked = ranked.astype(np.int64)
    rows = np.arange(ranked.shape[0])[:, None]
    n_cols = ranked.shape[1]
    if ignored is not None:
        padded = ranked < 0
        invalid = padded | ignored.lookup(rows, ranked)
        n_kept = n_cols - invalid.sum(axis=1)
        # a row lists all of its query's candidates when it covers every reference or ends in
        # padding; otherwise references beyond it move up when ignored ones are dropped
        complete = padded.any(axis=1) | (n_cols >= hard.shape[1])
        # keep the order: sort key 0 for valid entries, 1 for ignored ones (stable)
        order = np.argsort(invalid, axis=1, kind="stable")
        ranked = np.where(
            np.take_along_axis(invalid, order, axis=1),
            -1,
            np.take_along_axis(ranked, order, axis=1),
        )
    ks = [int(k) for k in ks]
    for k in ks:
        if k < 1:
            raise ValueError(f"recall@k needs k >= 1, got {k}")
        if k > n_cols and n_cols < hard.shape[1]:
            raise ValueError(
                f"recall@{k} needs at least {k} ranked references per query (or all "
                f"{hard.shape[1]}); ranked_indices has shape {ranked.shape}"
            )
    has = hard.row_any()
    n_pos = int(has.sum())
    if n_pos == 0 or n_cols == 0:
        return {k: 0.0 for k in ks}
    hit = np.logical_or.accumulate(hard.lookup(rows, ranked), axis=1)
    out = {}
    for k in ks:
        found = hit[:, min(k, n_cols) - 1]
        if ignored is not None:
            unknown = np.flatnonzero(has & ~found & ~complete & (n_kept < k))
            if unknown.size:
                q = int(unknown[0])
                raise ValueError(
                    f"recall@{k} cannot be decided for {unknown.size} queries: e.g. query {q} "
                    f"keeps {int(n_kept[q])} of its {n_cols} ranked references once the "
                    "soft-but-not-hard ones are dropped, none of them a true match, and its "
                    f"next ones lie beyond the ranking; rank more than {n_cols} references per "
                    "query (e.g. a larger matching.k)"
                )
        out[k] = float(found[has].mean())
    return out
